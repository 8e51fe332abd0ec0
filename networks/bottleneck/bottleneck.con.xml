<connections>
  <connection from="EB_in" to="EB_neck" fromLane="0" toLane="0"/>
  <connection from="EB_in" to="EB_neck" fromLane="1" toLane="0"/>
  <connection from="EB_in" to="EB_neck" fromLane="2" toLane="0"/>
  <connection from="EB_in" to="EB_neck" fromLane="3" toLane="0"/>
  <connection from="EB_neck" to="EB_out" fromLane="0" toLane="0"/>
  <connection from="EB_neck" to="EB_out" fromLane="0" toLane="1"/>
  <connection from="EB_neck" to="EB_out" fromLane="0" toLane="2"/>
  <connection from="EB_neck" to="EB_out" fromLane="0" toLane="3"/>
  <connection from="WB_in" to="WB_neck" fromLane="0" toLane="0"/>
  <connection from="WB_in" to="WB_neck" fromLane="1" toLane="0"/>
  <connection from="WB_in" to="WB_neck" fromLane="2" toLane="0"/>
  <connection from="WB_in" to="WB_neck" fromLane="3" toLane="0"/>
  <connection from="WB_neck" to="WB_out" fromLane="0" toLane="0"/>
  <connection from="WB_neck" to="WB_out" fromLane="0" toLane="1"/>
  <connection from="WB_neck" to="WB_out" fromLane="0" toLane="2"/>
  <connection from="WB_neck" to="WB_out" fromLane="0" toLane="3"/>
</connections>
