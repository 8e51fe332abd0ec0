<nodes>
  <node id="C" x="0" y="0" type="priority" radius="8.25"/>
  <node id="N" x="0" y="75.25" type="dead_end"/>
  <node id="S" x="0" y="-75.25" type="dead_end"/>
  <node id="E" x="75.25" y="0" type="dead_end"/>
  <node id="W" x="-75.25" y="0" type="dead_end"/>
</nodes>
