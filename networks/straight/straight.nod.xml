<nodes>
  <node id="A" x="0" y="0" type="dead_end"/>
  <node id="B" x="100" y="0" type="dead_end"/>
</nodes>
