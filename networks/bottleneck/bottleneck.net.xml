<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-7.00,180.00,7.00" origBoundary="0.00,-7.00,180.00,7.00" projParameter="!"/>

    <edge id=":EBm_0" function="internal">
        <lane id=":EBm_0_0" index="0" speed="22.22" length="21.21" width="3.50" shape="60.00,-12.25 67.19,-10.61 72.36,-7.00 76.35,-3.39 80.00,-1.75"/>
        <lane id=":EBm_0_1" index="1" speed="22.22" length="21.21" width="3.50" shape="60.00,-8.75 66.89,-7.66 72.10,-5.25 76.26,-2.84 80.00,-1.75"/>
        <lane id=":EBm_0_2" index="2" speed="22.22" length="21.21" width="3.50" shape="60.00,-5.25 66.70,-4.70 71.93,-3.50 76.19,-2.30 80.00,-1.75"/>
        <lane id=":EBm_0_3" index="3" speed="22.22" length="21.21" width="3.50" shape="60.00,-1.75 80.00,-1.75"/>
    </edge>
    <edge id=":EBx_0" function="internal">
        <lane id=":EBx_0_0" index="0" speed="22.22" length="21.21" width="3.50" shape="100.00,-1.75 103.65,-3.39 107.64,-7.00 112.81,-10.61 120.00,-12.25"/>
        <lane id=":EBx_0_1" index="1" speed="22.22" length="21.21" width="3.50" shape="100.00,-1.75 103.74,-2.84 107.90,-5.25 113.11,-7.66 120.00,-8.75"/>
        <lane id=":EBx_0_2" index="2" speed="22.22" length="21.21" width="3.50" shape="100.00,-1.75 103.81,-2.30 108.07,-3.50 113.30,-4.70 120.00,-5.25"/>
        <lane id=":EBx_0_3" index="3" speed="22.22" length="21.21" width="3.50" shape="100.00,-1.75 120.00,-1.75"/>
    </edge>
    <edge id=":WBm_0" function="internal">
        <lane id=":WBm_0_0" index="0" speed="22.22" length="21.21" width="3.50" shape="120.00,12.25 112.81,10.61 107.64,7.00 103.65,3.39 100.00,1.75"/>
        <lane id=":WBm_0_1" index="1" speed="22.22" length="21.21" width="3.50" shape="120.00,8.75 113.11,7.66 107.90,5.25 103.74,2.84 100.00,1.75"/>
        <lane id=":WBm_0_2" index="2" speed="22.22" length="21.21" width="3.50" shape="120.00,5.25 113.30,4.70 108.07,3.50 103.81,2.30 100.00,1.75"/>
        <lane id=":WBm_0_3" index="3" speed="22.22" length="21.21" width="3.50" shape="120.00,1.75 100.00,1.75"/>
    </edge>
    <edge id=":WBx_0" function="internal">
        <lane id=":WBx_0_0" index="0" speed="22.22" length="21.21" width="3.50" shape="80.00,1.75 76.35,3.39 72.36,7.00 67.19,10.61 60.00,12.25"/>
        <lane id=":WBx_0_1" index="1" speed="22.22" length="21.21" width="3.50" shape="80.00,1.75 76.26,2.84 72.10,5.25 66.89,7.66 60.00,8.75"/>
        <lane id=":WBx_0_2" index="2" speed="22.22" length="21.21" width="3.50" shape="80.00,1.75 76.19,2.30 71.93,3.50 66.70,4.70 60.00,5.25"/>
        <lane id=":WBx_0_3" index="3" speed="22.22" length="21.21" width="3.50" shape="80.00,1.75 60.00,1.75"/>
    </edge>

    <edge id="EB_in" from="EBs" to="EBm" priority="-1" shape="0.00,0.00 60.00,0.00">
        <lane id="EB_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="0.00,-12.25 60.00,-12.25"/>
        <lane id="EB_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="0.00,-8.75 60.00,-8.75"/>
        <lane id="EB_in_2" index="2" speed="22.22" length="60.00" width="3.50" shape="0.00,-5.25 60.00,-5.25"/>
        <lane id="EB_in_3" index="3" speed="22.22" length="60.00" width="3.50" shape="0.00,-1.75 60.00,-1.75"/>
    </edge>
    <edge id="EB_neck" from="EBm" to="EBx" priority="-1" shape="80.00,0.00 100.00,0.00">
        <lane id="EB_neck_0" index="0" speed="22.22" length="20.00" width="3.50" shape="80.00,-1.75 100.00,-1.75"/>
    </edge>
    <edge id="EB_out" from="EBx" to="EBe" priority="-1" shape="120.00,0.00 180.00,0.00">
        <lane id="EB_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="120.00,-12.25 180.00,-12.25"/>
        <lane id="EB_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="120.00,-8.75 180.00,-8.75"/>
        <lane id="EB_out_2" index="2" speed="22.22" length="60.00" width="3.50" shape="120.00,-5.25 180.00,-5.25"/>
        <lane id="EB_out_3" index="3" speed="22.22" length="60.00" width="3.50" shape="120.00,-1.75 180.00,-1.75"/>
    </edge>
    <edge id="WB_in" from="WBs" to="WBm" priority="-1" shape="180.00,0.00 120.00,0.00">
        <lane id="WB_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="180.00,12.25 120.00,12.25"/>
        <lane id="WB_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="180.00,8.75 120.00,8.75"/>
        <lane id="WB_in_2" index="2" speed="22.22" length="60.00" width="3.50" shape="180.00,5.25 120.00,5.25"/>
        <lane id="WB_in_3" index="3" speed="22.22" length="60.00" width="3.50" shape="180.00,1.75 120.00,1.75"/>
    </edge>
    <edge id="WB_neck" from="WBm" to="WBx" priority="-1" shape="100.00,0.00 80.00,0.00">
        <lane id="WB_neck_0" index="0" speed="22.22" length="20.00" width="3.50" shape="100.00,1.75 80.00,1.75"/>
    </edge>
    <edge id="WB_out" from="WBx" to="WBe" priority="-1" shape="60.00,0.00 0.00,0.00">
        <lane id="WB_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="60.00,12.25 0.00,12.25"/>
        <lane id="WB_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="60.00,8.75 0.00,8.75"/>
        <lane id="WB_out_2" index="2" speed="22.22" length="60.00" width="3.50" shape="60.00,5.25 0.00,5.25"/>
        <lane id="WB_out_3" index="3" speed="22.22" length="60.00" width="3.50" shape="60.00,1.75 0.00,1.75"/>
    </edge>

    <junction id="EBe" type="dead_end" x="180.00" y="-7.00" incLanes="EB_out_0 EB_out_1 EB_out_2 EB_out_3" intLanes="" shape="180.00,-14.00 180.00,0.00"/>
    <junction id="EBm" type="priority" x="70.00" y="-7.00" incLanes="EB_in_0 EB_in_1 EB_in_2 EB_in_3" intLanes=":EBm_0_0 :EBm_0_1 :EBm_0_2 :EBm_0_3" shape="80.00,0.00 80.00,-3.50 75.38,-4.28 72.30,-6.22 67.70,-11.28 64.62,-13.22 60.00,-14.00 60.00,0.00">
        <request index="0" response="1110" foes="1110" cont="0"/>
        <request index="1" response="1100" foes="1101" cont="0"/>
        <request index="2" response="1000" foes="1011" cont="0"/>
        <request index="3" response="0000" foes="0111" cont="0"/>
    </junction>
    <junction id="EBs" type="dead_end" x="0.00" y="-7.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-14.00"/>
    <junction id="EBx" type="priority" x="110.00" y="-7.00" incLanes="EB_neck_0" intLanes=":EBx_0_0 :EBx_0_1 :EBx_0_2 :EBx_0_3" shape="120.00,0.00 120.00,-14.00 115.38,-13.22 112.30,-11.28 107.70,-6.22 104.62,-4.28 100.00,-3.50 100.00,0.00">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="WBe" type="dead_end" x="0.00" y="7.00" incLanes="WB_out_0 WB_out_1 WB_out_2 WB_out_3" intLanes="" shape="0.00,14.00 0.00,0.00"/>
    <junction id="WBm" type="priority" x="110.00" y="7.00" incLanes="WB_in_0 WB_in_1 WB_in_2 WB_in_3" intLanes=":WBm_0_0 :WBm_0_1 :WBm_0_2 :WBm_0_3" shape="120.00,14.00 120.00,0.00 100.00,0.00 100.00,3.50 104.62,4.28 107.70,6.22 112.30,11.28 115.38,13.22">
        <request index="0" response="1110" foes="1110" cont="0"/>
        <request index="1" response="1100" foes="1101" cont="0"/>
        <request index="2" response="1000" foes="1011" cont="0"/>
        <request index="3" response="0000" foes="0111" cont="0"/>
    </junction>
    <junction id="WBs" type="dead_end" x="180.00" y="7.00" incLanes="" intLanes="" shape="180.00,0.00 180.00,14.00"/>
    <junction id="WBx" type="priority" x="70.00" y="7.00" incLanes="WB_neck_0" intLanes=":WBx_0_0 :WBx_0_1 :WBx_0_2 :WBx_0_3" shape="80.00,3.50 80.00,0.00 60.00,0.00 60.00,14.00 64.62,13.22 67.70,11.28 72.30,6.22 75.38,4.28">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>

    <connection from="EB_in" to="EB_neck" fromLane="0" toLane="0" via=":EBm_0_0" dir="s" state="m"/>
    <connection from="EB_in" to="EB_neck" fromLane="1" toLane="0" via=":EBm_0_1" dir="s" state="m"/>
    <connection from="EB_in" to="EB_neck" fromLane="2" toLane="0" via=":EBm_0_2" dir="s" state="m"/>
    <connection from="EB_in" to="EB_neck" fromLane="3" toLane="0" keepClear="0" via=":EBm_0_3" dir="s" state="M"/>
    <connection from="EB_neck" to="EB_out" fromLane="0" toLane="0" via=":EBx_0_0" dir="s" state="M"/>
    <connection from="EB_neck" to="EB_out" fromLane="0" toLane="1" via=":EBx_0_1" dir="s" state="M"/>
    <connection from="EB_neck" to="EB_out" fromLane="0" toLane="2" via=":EBx_0_2" dir="s" state="M"/>
    <connection from="EB_neck" to="EB_out" fromLane="0" toLane="3" via=":EBx_0_3" dir="s" state="M"/>
    <connection from="WB_in" to="WB_neck" fromLane="0" toLane="0" via=":WBm_0_0" dir="s" state="m"/>
    <connection from="WB_in" to="WB_neck" fromLane="1" toLane="0" via=":WBm_0_1" dir="s" state="m"/>
    <connection from="WB_in" to="WB_neck" fromLane="2" toLane="0" via=":WBm_0_2" dir="s" state="m"/>
    <connection from="WB_in" to="WB_neck" fromLane="3" toLane="0" keepClear="0" via=":WBm_0_3" dir="s" state="M"/>
    <connection from="WB_neck" to="WB_out" fromLane="0" toLane="0" via=":WBx_0_0" dir="s" state="M"/>
    <connection from="WB_neck" to="WB_out" fromLane="0" toLane="1" via=":WBx_0_1" dir="s" state="M"/>
    <connection from="WB_neck" to="WB_out" fromLane="0" toLane="2" via=":WBx_0_2" dir="s" state="M"/>
    <connection from="WB_neck" to="WB_out" fromLane="0" toLane="3" via=":WBx_0_3" dir="s" state="M"/>

    <connection from=":EBm_0" to="EB_neck" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":EBm_0" to="EB_neck" fromLane="1" toLane="0" dir="s" state="M"/>
    <connection from=":EBm_0" to="EB_neck" fromLane="2" toLane="0" dir="s" state="M"/>
    <connection from=":EBm_0" to="EB_neck" fromLane="3" toLane="0" dir="s" state="M"/>
    <connection from=":EBx_0" to="EB_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":EBx_0" to="EB_out" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":EBx_0" to="EB_out" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":EBx_0" to="EB_out" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from=":WBm_0" to="WB_neck" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":WBm_0" to="WB_neck" fromLane="1" toLane="0" dir="s" state="M"/>
    <connection from=":WBm_0" to="WB_neck" fromLane="2" toLane="0" dir="s" state="M"/>
    <connection from=":WBm_0" to="WB_neck" fromLane="3" toLane="0" dir="s" state="M"/>
    <connection from=":WBx_0" to="WB_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":WBx_0" to="WB_out" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":WBx_0" to="WB_out" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":WBx_0" to="WB_out" fromLane="3" toLane="3" dir="s" state="M"/>

</net>
