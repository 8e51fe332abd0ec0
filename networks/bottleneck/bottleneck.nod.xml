<nodes>
  <node id="EBs" x="0" y="-7" type="dead_end"/>
  <node id="EBm" x="70" y="-7" type="priority"/>
  <node id="EBx" x="110" y="-7" type="priority"/>
  <node id="EBe" x="180" y="-7" type="dead_end"/>
  <node id="WBs" x="180" y="7" type="dead_end"/>
  <node id="WBm" x="110" y="7" type="priority"/>
  <node id="WBx" x="70" y="7" type="priority"/>
  <node id="WBe" x="0" y="7" type="dead_end"/>
</nodes>
