<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-75.25,-75.25,75.25,75.25" origBoundary="-75.25,-75.25,75.25,75.25" projParameter="!"/>

    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="8.52" length="16.13" width="3.50" shape="-5.25,15.25 -5.88,10.88 -7.75,7.75 -10.88,5.88 -15.25,5.25"/>
    </edge>
    <edge id=":C_1" function="internal">
        <lane id=":C_1_0" index="0" speed="22.22" length="30.50" width="3.50" shape="-5.25,15.25 -5.25,-15.25"/>
    </edge>
    <edge id=":C_2" function="internal">
        <lane id=":C_2_0" index="0" speed="11.62" length="11.19" width="3.50" shape="-5.25,15.25 -3.30,8.30 -0.92,5.12"/>
    </edge>
    <edge id=":C_3" function="internal">
        <lane id=":C_3_0" index="0" speed="5.84" length="6.74" width="3.50" shape="-5.25,15.25 -2.62,11.31 -0.83,10.42"/>
    </edge>
    <edge id=":C_4" function="internal">
        <lane id=":C_4_0" index="0" speed="9.81" length="5.86" width="3.50" shape="-1.75,15.25 -2.58,9.44"/>
    </edge>
    <edge id=":C_5" function="internal">
        <lane id=":C_5_0" index="0" speed="22.22" length="30.50" width="3.50" shape="-1.75,15.25 -1.75,-15.25"/>
    </edge>
    <edge id=":C_6" function="internal">
        <lane id=":C_6_0" index="0" speed="10.67" length="3.57" width="3.50" shape="-1.75,15.25 -0.87,11.79"/>
    </edge>
    <edge id=":C_28" function="internal">
        <lane id=":C_28_0" index="0" speed="11.62" length="19.82" width="3.50" shape="-0.92,5.12 1.67,1.67 8.30,-3.30 15.25,-5.25"/>
    </edge>
    <edge id=":C_29" function="internal">
        <lane id=":C_29_0" index="0" speed="5.84" length="8.60" width="3.50" shape="-0.83,10.42 0.00,10.00 2.62,11.31 5.25,15.25"/>
    </edge>
    <edge id=":C_30" function="internal">
        <lane id=":C_30_0" index="0" speed="9.81" length="15.91" width="3.50" shape="-2.58,9.44 -2.59,9.34 -5.12,5.12 -9.34,2.59 -15.25,1.75"/>
    </edge>
    <edge id=":C_31" function="internal">
        <lane id=":C_31_0" index="0" speed="10.67" length="22.39" width="3.50" shape="-0.87,11.79 -0.22,9.21 3.74,3.74 9.21,-0.22 15.25,-1.75"/>
    </edge>
    <edge id=":C_7" function="internal">
        <lane id=":C_7_0" index="0" speed="8.52" length="16.13" width="3.50" shape="15.25,5.25 10.88,5.88 7.75,7.75 5.88,10.88 5.25,15.25"/>
    </edge>
    <edge id=":C_8" function="internal">
        <lane id=":C_8_0" index="0" speed="22.22" length="30.50" width="3.50" shape="15.25,5.25 -15.25,5.25"/>
    </edge>
    <edge id=":C_9" function="internal">
        <lane id=":C_9_0" index="0" speed="11.62" length="31.01" width="3.50" shape="15.25,5.25 8.30,3.30 1.67,-1.67 -3.30,-8.30 -5.25,-15.25"/>
    </edge>
    <edge id=":C_10" function="internal">
        <lane id=":C_10_0" index="0" speed="5.84" length="15.33" width="3.50" shape="15.25,5.25 11.31,2.62 10.00,0.00 11.31,-2.62 15.25,-5.25"/>
    </edge>
    <edge id=":C_11" function="internal">
        <lane id=":C_11_0" index="0" speed="9.81" length="21.77" width="3.50" shape="15.25,1.75 9.34,2.59 5.12,5.12 2.59,9.34 1.75,15.25"/>
    </edge>
    <edge id=":C_12" function="internal">
        <lane id=":C_12_0" index="0" speed="22.22" length="30.50" width="3.50" shape="15.25,1.75 -15.25,1.75"/>
    </edge>
    <edge id=":C_13" function="internal">
        <lane id=":C_13_0" index="0" speed="10.67" length="25.96" width="3.50" shape="15.25,1.75 9.21,0.22 3.74,-3.74 -0.22,-9.21 -1.75,-15.25"/>
    </edge>
    <edge id=":C_14" function="internal">
        <lane id=":C_14_0" index="0" speed="8.52" length="16.13" width="3.50" shape="5.25,-15.25 5.88,-10.88 7.75,-7.75 10.88,-5.88 15.25,-5.25"/>
    </edge>
    <edge id=":C_15" function="internal">
        <lane id=":C_15_0" index="0" speed="22.22" length="30.50" width="3.50" shape="5.25,-15.25 5.25,15.25"/>
    </edge>
    <edge id=":C_16" function="internal">
        <lane id=":C_16_0" index="0" speed="11.62" length="11.19" width="3.50" shape="5.25,-15.25 3.30,-8.30 0.92,-5.12"/>
    </edge>
    <edge id=":C_17" function="internal">
        <lane id=":C_17_0" index="0" speed="5.84" length="6.74" width="3.50" shape="5.25,-15.25 2.62,-11.31 0.83,-10.42"/>
    </edge>
    <edge id=":C_18" function="internal">
        <lane id=":C_18_0" index="0" speed="9.81" length="5.86" width="3.50" shape="1.75,-15.25 2.58,-9.44"/>
    </edge>
    <edge id=":C_19" function="internal">
        <lane id=":C_19_0" index="0" speed="22.22" length="30.50" width="3.50" shape="1.75,-15.25 1.75,15.25"/>
    </edge>
    <edge id=":C_20" function="internal">
        <lane id=":C_20_0" index="0" speed="10.67" length="3.57" width="3.50" shape="1.75,-15.25 0.87,-11.79"/>
    </edge>
    <edge id=":C_32" function="internal">
        <lane id=":C_32_0" index="0" speed="11.62" length="19.82" width="3.50" shape="0.92,-5.12 -1.67,-1.67 -8.30,3.30 -15.25,5.25"/>
    </edge>
    <edge id=":C_33" function="internal">
        <lane id=":C_33_0" index="0" speed="5.84" length="8.60" width="3.50" shape="0.83,-10.42 0.00,-10.00 -2.62,-11.31 -5.25,-15.25"/>
    </edge>
    <edge id=":C_34" function="internal">
        <lane id=":C_34_0" index="0" speed="9.81" length="15.91" width="3.50" shape="2.58,-9.44 2.59,-9.34 5.12,-5.12 9.34,-2.59 15.25,-1.75"/>
    </edge>
    <edge id=":C_35" function="internal">
        <lane id=":C_35_0" index="0" speed="10.67" length="22.39" width="3.50" shape="0.87,-11.79 0.22,-9.21 -3.74,-3.74 -9.21,0.22 -15.25,1.75"/>
    </edge>
    <edge id=":C_21" function="internal">
        <lane id=":C_21_0" index="0" speed="8.52" length="16.13" width="3.50" shape="-15.25,-5.25 -10.88,-5.88 -7.75,-7.75 -5.88,-10.88 -5.25,-15.25"/>
    </edge>
    <edge id=":C_22" function="internal">
        <lane id=":C_22_0" index="0" speed="22.22" length="30.50" width="3.50" shape="-15.25,-5.25 15.25,-5.25"/>
    </edge>
    <edge id=":C_23" function="internal">
        <lane id=":C_23_0" index="0" speed="11.62" length="31.01" width="3.50" shape="-15.25,-5.25 -8.30,-3.30 -1.67,1.67 3.30,8.30 5.25,15.25"/>
    </edge>
    <edge id=":C_24" function="internal">
        <lane id=":C_24_0" index="0" speed="5.84" length="15.33" width="3.50" shape="-15.25,-5.25 -11.31,-2.62 -10.00,0.00 -11.31,2.62 -15.25,5.25"/>
    </edge>
    <edge id=":C_25" function="internal">
        <lane id=":C_25_0" index="0" speed="9.81" length="21.77" width="3.50" shape="-15.25,-1.75 -9.34,-2.59 -5.12,-5.12 -2.59,-9.34 -1.75,-15.25"/>
    </edge>
    <edge id=":C_26" function="internal">
        <lane id=":C_26_0" index="0" speed="22.22" length="30.50" width="3.50" shape="-15.25,-1.75 15.25,-1.75"/>
    </edge>
    <edge id=":C_27" function="internal">
        <lane id=":C_27_0" index="0" speed="10.67" length="25.96" width="3.50" shape="-15.25,-1.75 -9.21,-0.22 -3.74,3.74 0.22,9.21 1.75,15.25"/>
    </edge>

    <edge id="E_in" from="E" to="C" priority="-1">
        <lane id="E_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="75.25,5.25 15.25,5.25"/>
        <lane id="E_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="75.25,1.75 15.25,1.75"/>
    </edge>
    <edge id="E_out" from="C" to="E" priority="-1">
        <lane id="E_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="15.25,-5.25 75.25,-5.25"/>
        <lane id="E_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="15.25,-1.75 75.25,-1.75"/>
    </edge>
    <edge id="N_in" from="N" to="C" priority="-1">
        <lane id="N_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-5.25,75.25 -5.25,15.25"/>
        <lane id="N_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-1.75,75.25 -1.75,15.25"/>
    </edge>
    <edge id="N_out" from="C" to="N" priority="-1">
        <lane id="N_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="5.25,15.25 5.25,75.25"/>
        <lane id="N_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="1.75,15.25 1.75,75.25"/>
    </edge>
    <edge id="S_in" from="S" to="C" priority="-1">
        <lane id="S_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="5.25,-75.25 5.25,-15.25"/>
        <lane id="S_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="1.75,-75.25 1.75,-15.25"/>
    </edge>
    <edge id="S_out" from="C" to="S" priority="-1">
        <lane id="S_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-5.25,-15.25 -5.25,-75.25"/>
        <lane id="S_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-1.75,-15.25 -1.75,-75.25"/>
    </edge>
    <edge id="W_in" from="W" to="C" priority="-1">
        <lane id="W_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-75.25,-5.25 -15.25,-5.25"/>
        <lane id="W_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-75.25,-1.75 -15.25,-1.75"/>
    </edge>
    <edge id="W_out" from="C" to="W" priority="-1">
        <lane id="W_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-15.25,5.25 -75.25,5.25"/>
        <lane id="W_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-15.25,1.75 -75.25,1.75"/>
    </edge>

    <junction id="C" type="priority" x="0.00" y="0.00" incLanes="N_in_0 N_in_1 E_in_0 E_in_1 S_in_0 S_in_1 W_in_0 W_in_1" intLanes=":C_0_0 :C_1_0 :C_28_0 :C_29_0 :C_30_0 :C_5_0 :C_31_0 :C_7_0 :C_8_0 :C_9_0 :C_10_0 :C_11_0 :C_12_0 :C_13_0 :C_14_0 :C_15_0 :C_32_0 :C_33_0 :C_34_0 :C_19_0 :C_35_0 :C_21_0 :C_22_0 :C_23_0 :C_24_0 :C_25_0 :C_26_0 :C_27_0" shape="-7.00,15.25 7.00,15.25 7.23,12.73 7.92,10.67 9.06,9.06 10.67,7.92 12.73,7.23 15.25,7.00 15.25,-7.00 12.73,-7.23 10.67,-7.92 9.06,-9.06 7.92,-10.67 7.23,-12.73 7.00,-15.25 -7.00,-15.25 -7.23,-12.73 -7.92,-10.67 -9.06,-9.06 -10.67,-7.92 -12.73,-7.23 -15.25,-7.00 -15.25,7.00 -12.73,7.23 -10.67,7.92 -9.06,9.06 -7.92,10.67 -7.23,12.73" radius="8.25">
        <request index="0"  response="0000000000000000000000000000" foes="0001000100010001000100000000" cont="0"/>
        <request index="1"  response="0000000000000000000000000000" foes="1110111100110011001100010000" cont="0"/>
        <request index="2"  response="0000000011001100000000100000" foes="1100110011001111011100110000" cont="1"/>
        <request index="3"  response="1000100010001000100010000000" foes="1000100010001000100010000000" cont="1"/>
        <request index="4"  response="0000000000000000000000000110" foes="0001000100010001000100000110" cont="1"/>
        <request index="5"  response="0000000000000000000000000000" foes="1110111100110011001100000100" cont="0"/>
        <request index="6"  response="0000000011001100000000000000" foes="1100110011001111011100000000" cont="1"/>
        <request index="7"  response="0000000010001000000000000000" foes="1000100010001000000000001000" cont="0"/>
        <request index="8"  response="0000000110011000000001110111" foes="1001100110011000100001110111" cont="0"/>
        <request index="9"  response="0110011110011001000001100110" foes="0110011110111001100001100110" cont="0"/>
        <request index="10" response="0100010001000100000001000100" foes="0100010001000100000001000100" cont="0"/>
        <request index="11" response="0000000010001000001100000000" foes="1000100010001000001100001000" cont="0"/>
        <request index="12" response="0000000110011000000001110111" foes="1001100110011000001001110111" cont="0"/>
        <request index="13" response="0110011110011000000001100110" foes="0110011110111000000001100110" cont="0"/>
        <request index="14" response="0000000000000000000000000000" foes="0100010000000000010001000100" cont="0"/>
        <request index="15" response="0000000000000000000000000000" foes="1100110001000011101111001100" cont="0"/>
        <request index="16" response="0000000010000000000000110011" foes="1101110011000011001100110011" cont="1"/>
        <request index="17" response="0010001000000010001000100010" foes="0010001000000010001000100010" cont="1"/>
        <request index="18" response="0000000000011000000000000000" foes="0100010000011000010001000100" cont="1"/>
        <request index="19" response="0000000000000000000000000000" foes="1100110000010011101111001100" cont="0"/>
        <request index="20" response="0000000000000000000000110011" foes="1101110000000011001100110011" cont="1"/>
        <request index="21" response="0000000000000000000000100010" foes="0000000000100010001000100010" cont="0"/>
        <request index="22" response="0000000111011100000001100110" foes="0010000111011110011001100110" cont="0"/>
        <request index="23" response="0100000110011001100111100110" foes="0110000110011001100111101110" cont="0"/>
        <request index="24" response="0000000100010001000100010001" foes="0000000100010001000100010001" cont="0"/>
        <request index="25" response="0000110000000000000000100010" foes="0000110000100010001000100010" cont="0"/>
        <request index="26" response="0000000111011100000001100110" foes="0000100111011110011001100110" cont="0"/>
        <request index="27" response="0000000110011001100111100110" foes="0000000110011001100111101110" cont="0"/>
    </junction>
    <junction id="E" type="dead_end" x="75.25" y="0.00" incLanes="E_out_0 E_out_1" intLanes="" shape="75.25,0.00 75.25,-7.00 75.25,0.00"/>
    <junction id="N" type="dead_end" x="0.00" y="75.25" incLanes="N_out_0 N_out_1" intLanes="" shape="0.00,75.25 7.00,75.25 0.00,75.25"/>
    <junction id="S" type="dead_end" x="0.00" y="-75.25" incLanes="S_out_0 S_out_1" intLanes="" shape="0.00,-75.25 -7.00,-75.25 0.00,-75.25"/>
    <junction id="W" type="dead_end" x="-75.25" y="0.00" incLanes="W_out_0 W_out_1" intLanes="" shape="-75.25,0.00 -75.25,7.00 -75.25,0.00"/>

    <junction id=":C_28_0" type="internal" x="-0.92" y="5.12" incLanes=":C_2_0 S_in_0 S_in_1" intLanes=":C_5_0 :C_8_0 :C_9_0 :C_10_0 :C_12_0 :C_13_0 :C_14_0 :C_15_0 :C_18_0 :C_19_0 :C_22_0 :C_23_0 :C_26_0 :C_27_0"/>
    <junction id=":C_29_0" type="internal" x="-0.83" y="10.42" incLanes=":C_3_0 E_in_0 E_in_1 S_in_0 S_in_1 W_in_0 W_in_1" intLanes=":C_7_0 :C_11_0 :C_15_0 :C_19_0 :C_23_0 :C_27_0"/>
    <junction id=":C_30_0" type="internal" x="-2.58" y="9.44" incLanes=":C_4_0 N_in_0" intLanes=":C_1_0 :C_2_0 :C_8_0 :C_12_0 :C_16_0 :C_20_0 :C_24_0"/>
    <junction id=":C_31_0" type="internal" x="-0.87" y="11.79" incLanes=":C_6_0 S_in_0 S_in_1" intLanes=":C_8_0 :C_9_0 :C_10_0 :C_12_0 :C_13_0 :C_14_0 :C_15_0 :C_18_0 :C_19_0 :C_22_0 :C_23_0 :C_26_0 :C_27_0"/>
    <junction id=":C_32_0" type="internal" x="0.92" y="-5.12" incLanes=":C_16_0 N_in_0 N_in_1" intLanes=":C_0_0 :C_1_0 :C_4_0 :C_5_0 :C_8_0 :C_9_0 :C_12_0 :C_13_0 :C_19_0 :C_22_0 :C_23_0 :C_24_0 :C_26_0 :C_27_0"/>
    <junction id=":C_33_0" type="internal" x="0.83" y="-10.42" incLanes=":C_17_0 E_in_0 E_in_1 N_in_0 N_in_1 W_in_0 W_in_1" intLanes=":C_1_0 :C_5_0 :C_9_0 :C_13_0 :C_21_0 :C_25_0"/>
    <junction id=":C_34_0" type="internal" x="2.58" y="-9.44" incLanes=":C_18_0 S_in_0" intLanes=":C_2_0 :C_6_0 :C_10_0 :C_15_0 :C_16_0 :C_22_0 :C_26_0"/>
    <junction id=":C_35_0" type="internal" x="0.87" y="-11.79" incLanes=":C_20_0 N_in_0 N_in_1" intLanes=":C_0_0 :C_1_0 :C_4_0 :C_5_0 :C_8_0 :C_9_0 :C_12_0 :C_13_0 :C_22_0 :C_23_0 :C_24_0 :C_26_0 :C_27_0"/>

    <connection from="E_in" to="N_out" fromLane="0" toLane="0" via=":C_7_0" dir="r" state="m"/>
    <connection from="E_in" to="W_out" fromLane="0" toLane="0" via=":C_8_0" dir="s" state="m"/>
    <connection from="E_in" to="S_out" fromLane="0" toLane="0" via=":C_9_0" dir="l" state="m"/>
    <connection from="E_in" to="E_out" fromLane="0" toLane="0" via=":C_10_0" dir="t" state="m"/>
    <connection from="E_in" to="N_out" fromLane="1" toLane="1" via=":C_11_0" dir="r" state="m"/>
    <connection from="E_in" to="W_out" fromLane="1" toLane="1" via=":C_12_0" dir="s" state="m"/>
    <connection from="E_in" to="S_out" fromLane="1" toLane="1" via=":C_13_0" dir="l" state="m"/>
    <connection from="N_in" to="W_out" fromLane="0" toLane="0" via=":C_0_0" dir="r" state="M"/>
    <connection from="N_in" to="S_out" fromLane="0" toLane="0" via=":C_1_0" dir="s" state="M"/>
    <connection from="N_in" to="E_out" fromLane="0" toLane="0" via=":C_2_0" dir="l" state="m"/>
    <connection from="N_in" to="N_out" fromLane="0" toLane="0" via=":C_3_0" dir="t" state="m"/>
    <connection from="N_in" to="W_out" fromLane="1" toLane="1" via=":C_4_0" dir="r" state="m"/>
    <connection from="N_in" to="S_out" fromLane="1" toLane="1" via=":C_5_0" dir="s" state="M"/>
    <connection from="N_in" to="E_out" fromLane="1" toLane="1" via=":C_6_0" dir="l" state="m"/>
    <connection from="S_in" to="E_out" fromLane="0" toLane="0" via=":C_14_0" dir="r" state="M"/>
    <connection from="S_in" to="N_out" fromLane="0" toLane="0" via=":C_15_0" dir="s" state="M"/>
    <connection from="S_in" to="W_out" fromLane="0" toLane="0" via=":C_16_0" dir="l" state="m"/>
    <connection from="S_in" to="S_out" fromLane="0" toLane="0" via=":C_17_0" dir="t" state="m"/>
    <connection from="S_in" to="E_out" fromLane="1" toLane="1" via=":C_18_0" dir="r" state="m"/>
    <connection from="S_in" to="N_out" fromLane="1" toLane="1" via=":C_19_0" dir="s" state="M"/>
    <connection from="S_in" to="W_out" fromLane="1" toLane="1" via=":C_20_0" dir="l" state="m"/>
    <connection from="W_in" to="S_out" fromLane="0" toLane="0" via=":C_21_0" dir="r" state="m"/>
    <connection from="W_in" to="E_out" fromLane="0" toLane="0" via=":C_22_0" dir="s" state="m"/>
    <connection from="W_in" to="N_out" fromLane="0" toLane="0" via=":C_23_0" dir="l" state="m"/>
    <connection from="W_in" to="W_out" fromLane="0" toLane="0" via=":C_24_0" dir="t" state="m"/>
    <connection from="W_in" to="S_out" fromLane="1" toLane="1" via=":C_25_0" dir="r" state="m"/>
    <connection from="W_in" to="E_out" fromLane="1" toLane="1" via=":C_26_0" dir="s" state="m"/>
    <connection from="W_in" to="N_out" fromLane="1" toLane="1" via=":C_27_0" dir="l" state="m"/>

    <connection from=":C_0" to="W_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_1" to="S_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_2" to="E_out" fromLane="0" toLane="0" via=":C_28_0" dir="l" state="m"/>
    <connection from=":C_28" to="E_out" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_3" to="N_out" fromLane="0" toLane="0" via=":C_29_0" dir="t" state="m"/>
    <connection from=":C_29" to="N_out" fromLane="0" toLane="0" dir="t" state="M"/>
    <connection from=":C_4" to="W_out" fromLane="0" toLane="1" via=":C_30_0" dir="r" state="m"/>
    <connection from=":C_30" to="W_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_5" to="S_out" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_6" to="E_out" fromLane="0" toLane="1" via=":C_31_0" dir="l" state="m"/>
    <connection from=":C_31" to="E_out" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":C_7" to="N_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_8" to="W_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_9" to="S_out" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_10" to="E_out" fromLane="0" toLane="0" dir="t" state="M"/>
    <connection from=":C_11" to="N_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_12" to="W_out" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_13" to="S_out" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":C_14" to="E_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_15" to="N_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_16" to="W_out" fromLane="0" toLane="0" via=":C_32_0" dir="l" state="m"/>
    <connection from=":C_32" to="W_out" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_17" to="S_out" fromLane="0" toLane="0" via=":C_33_0" dir="t" state="m"/>
    <connection from=":C_33" to="S_out" fromLane="0" toLane="0" dir="t" state="M"/>
    <connection from=":C_18" to="E_out" fromLane="0" toLane="1" via=":C_34_0" dir="r" state="m"/>
    <connection from=":C_34" to="E_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_19" to="N_out" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_20" to="W_out" fromLane="0" toLane="1" via=":C_35_0" dir="l" state="m"/>
    <connection from=":C_35" to="W_out" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":C_21" to="S_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":C_22" to="E_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_23" to="N_out" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":C_24" to="W_out" fromLane="0" toLane="0" dir="t" state="M"/>
    <connection from=":C_25" to="S_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":C_26" to="E_out" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_27" to="N_out" fromLane="0" toLane="1" dir="l" state="M"/>

</net>
