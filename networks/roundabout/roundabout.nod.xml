<nodes>
  <node id="rE" x="38.750" y="0.000" type="priority" radius="10.0"/>
  <node id="oE" x="111.660" y="0.000" type="dead_end"/>
  <node id="rN" x="0.000" y="38.750" type="priority" radius="10.0"/>
  <node id="oN" x="0.000" y="111.660" type="dead_end"/>
  <node id="rW" x="-38.750" y="0.000" type="priority" radius="10.0"/>
  <node id="oW" x="-111.660" y="0.000" type="dead_end"/>
  <node id="rS" x="-0.000" y="-38.750" type="priority" radius="10.0"/>
  <node id="oS" x="-0.000" y="-111.660" type="dead_end"/>
</nodes>
