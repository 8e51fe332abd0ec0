<edges>
  <edge id="EB_in" from="EBs" to="EBm" numLanes="4" speed="22.22" width="3.5" shape="0,0 60,0"/>
  <edge id="EB_neck" from="EBm" to="EBx" numLanes="1" speed="22.22" width="3.5" shape="80,0 100,0"/>
  <edge id="EB_out" from="EBx" to="EBe" numLanes="4" speed="22.22" width="3.5" shape="120,0 180,0"/>
  <edge id="WB_in" from="WBs" to="WBm" numLanes="4" speed="22.22" width="3.5" shape="180,0 120,0"/>
  <edge id="WB_neck" from="WBm" to="WBx" numLanes="1" speed="22.22" width="3.5" shape="100,0 80,0"/>
  <edge id="WB_out" from="WBx" to="WBe" numLanes="4" speed="22.22" width="3.5" shape="60,0 0,0"/>
</edges>
