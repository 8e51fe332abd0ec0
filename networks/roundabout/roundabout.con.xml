<connections>
  <connection from="E_in" to="rE2rN" fromLane="0" toLane="0"/>
  <connection from="rS2rE" to="rE2rN" fromLane="0" toLane="0"/>
  <connection from="rS2rE" to="E_out" fromLane="0" toLane="0"/>
  <connection from="E_in" to="rE2rN" fromLane="1" toLane="1"/>
  <connection from="rS2rE" to="rE2rN" fromLane="1" toLane="1"/>
  <connection from="rS2rE" to="E_out" fromLane="1" toLane="1"/>
  <connection from="N_in" to="rN2rW" fromLane="0" toLane="0"/>
  <connection from="rE2rN" to="rN2rW" fromLane="0" toLane="0"/>
  <connection from="rE2rN" to="N_out" fromLane="0" toLane="0"/>
  <connection from="N_in" to="rN2rW" fromLane="1" toLane="1"/>
  <connection from="rE2rN" to="rN2rW" fromLane="1" toLane="1"/>
  <connection from="rE2rN" to="N_out" fromLane="1" toLane="1"/>
  <connection from="W_in" to="rW2rS" fromLane="0" toLane="0"/>
  <connection from="rN2rW" to="rW2rS" fromLane="0" toLane="0"/>
  <connection from="rN2rW" to="W_out" fromLane="0" toLane="0"/>
  <connection from="W_in" to="rW2rS" fromLane="1" toLane="1"/>
  <connection from="rN2rW" to="rW2rS" fromLane="1" toLane="1"/>
  <connection from="rN2rW" to="W_out" fromLane="1" toLane="1"/>
  <connection from="S_in" to="rS2rE" fromLane="0" toLane="0"/>
  <connection from="rW2rS" to="rS2rE" fromLane="0" toLane="0"/>
  <connection from="rW2rS" to="S_out" fromLane="0" toLane="0"/>
  <connection from="S_in" to="rS2rE" fromLane="1" toLane="1"/>
  <connection from="rW2rS" to="rS2rE" fromLane="1" toLane="1"/>
  <connection from="rW2rS" to="S_out" fromLane="1" toLane="1"/>
</connections>
