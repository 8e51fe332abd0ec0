<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-111.66,-111.66,111.66,111.66" origBoundary="-111.66,-111.66,111.66,111.66" projParameter="!"/>

    <edge id=":rE_0" function="internal">
        <lane id=":rE_0_0" index="0" speed="11.36" length="19.53" width="3.50" shape="51.66,5.25 47.24,5.95 43.33,8.06 39.91,11.57 36.99,16.49"/>
        <lane id=":rE_0_1" index="1" speed="12.76" length="24.84" width="3.50" shape="51.66,1.75 46.18,2.66 41.28,5.39 36.95,9.94 33.20,16.31"/>
    </edge>
    <edge id=":rE_2" function="internal">
        <lane id=":rE_2_0" index="0" speed="11.36" length="19.53" width="3.50" shape="36.99,-16.49 39.91,-11.57 43.33,-8.06 47.24,-5.95 51.66,-5.25"/>
    </edge>
    <edge id=":rE_3" function="internal">
        <lane id=":rE_3_0" index="0" speed="17.46" length="34.11" width="3.50" shape="36.99,-16.49 39.93,-8.24 40.91,0.00 39.93,8.24 36.99,16.49"/>
    </edge>
    <edge id=":rE_4" function="internal">
        <lane id=":rE_4_0" index="0" speed="12.76" length="5.28" width="3.50" shape="33.20,-16.31 35.88,-11.76"/>
    </edge>
    <edge id=":rE_5" function="internal">
        <lane id=":rE_5_0" index="0" speed="17.35" length="33.75" width="3.50" shape="33.20,-16.31 36.11,-8.16 37.08,-0.00 36.11,8.16 33.20,16.31"/>
    </edge>
    <edge id=":rE_6" function="internal">
        <lane id=":rE_6_0" index="0" speed="12.76" length="19.56" width="3.50" shape="35.88,-11.76 36.95,-9.94 41.28,-5.39 46.18,-2.66 51.66,-1.75"/>
    </edge>
    <edge id=":rN_0" function="internal">
        <lane id=":rN_0_0" index="0" speed="11.36" length="19.53" width="3.50" shape="-5.25,51.66 -5.95,47.24 -8.06,43.33 -11.57,39.91 -16.49,36.99"/>
        <lane id=":rN_0_1" index="1" speed="12.76" length="24.84" width="3.50" shape="-1.75,51.66 -2.66,46.18 -5.39,41.28 -9.94,36.95 -16.31,33.20"/>
    </edge>
    <edge id=":rN_2" function="internal">
        <lane id=":rN_2_0" index="0" speed="11.36" length="19.53" width="3.50" shape="16.49,36.99 11.57,39.91 8.06,43.33 5.95,47.24 5.25,51.66"/>
    </edge>
    <edge id=":rN_3" function="internal">
        <lane id=":rN_3_0" index="0" speed="17.46" length="34.11" width="3.50" shape="16.49,36.99 8.24,39.93 0.00,40.91 -8.24,39.93 -16.49,36.99"/>
    </edge>
    <edge id=":rN_4" function="internal">
        <lane id=":rN_4_0" index="0" speed="12.76" length="5.28" width="3.50" shape="16.31,33.20 11.76,35.88"/>
    </edge>
    <edge id=":rN_5" function="internal">
        <lane id=":rN_5_0" index="0" speed="17.35" length="33.75" width="3.50" shape="16.31,33.20 8.16,36.11 0.00,37.08 -8.16,36.11 -16.31,33.20"/>
    </edge>
    <edge id=":rN_6" function="internal">
        <lane id=":rN_6_0" index="0" speed="12.76" length="19.56" width="3.50" shape="11.76,35.88 9.94,36.95 5.39,41.28 2.66,46.18 1.75,51.66"/>
    </edge>
    <edge id=":rS_0" function="internal">
        <lane id=":rS_0_0" index="0" speed="11.36" length="19.53" width="3.50" shape="5.25,-51.66 5.95,-47.24 8.06,-43.33 11.57,-39.91 16.49,-36.99"/>
        <lane id=":rS_0_1" index="1" speed="12.76" length="24.84" width="3.50" shape="1.75,-51.66 2.66,-46.18 5.39,-41.28 9.94,-36.95 16.31,-33.20"/>
    </edge>
    <edge id=":rS_2" function="internal">
        <lane id=":rS_2_0" index="0" speed="11.36" length="19.53" width="3.50" shape="-16.49,-36.99 -11.57,-39.91 -8.06,-43.33 -5.95,-47.24 -5.25,-51.66"/>
    </edge>
    <edge id=":rS_3" function="internal">
        <lane id=":rS_3_0" index="0" speed="17.46" length="34.11" width="3.50" shape="-16.49,-36.99 -8.24,-39.93 0.00,-40.91 8.24,-39.93 16.49,-36.99"/>
    </edge>
    <edge id=":rS_4" function="internal">
        <lane id=":rS_4_0" index="0" speed="12.76" length="5.28" width="3.50" shape="-16.31,-33.20 -11.76,-35.88"/>
    </edge>
    <edge id=":rS_5" function="internal">
        <lane id=":rS_5_0" index="0" speed="17.35" length="33.75" width="3.50" shape="-16.31,-33.20 -8.16,-36.11 -0.00,-37.08 8.16,-36.11 16.31,-33.20"/>
    </edge>
    <edge id=":rS_6" function="internal">
        <lane id=":rS_6_0" index="0" speed="12.76" length="19.56" width="3.50" shape="-11.76,-35.88 -9.94,-36.95 -5.39,-41.28 -2.66,-46.18 -1.75,-51.66"/>
    </edge>
    <edge id=":rW_0" function="internal">
        <lane id=":rW_0_0" index="0" speed="11.36" length="19.53" width="3.50" shape="-36.99,16.49 -39.91,11.57 -43.33,8.06 -47.24,5.95 -51.66,5.25"/>
    </edge>
    <edge id=":rW_1" function="internal">
        <lane id=":rW_1_0" index="0" speed="17.46" length="34.11" width="3.50" shape="-36.99,16.49 -39.93,8.24 -40.91,0.00 -39.93,-8.24 -36.99,-16.49"/>
    </edge>
    <edge id=":rW_2" function="internal">
        <lane id=":rW_2_0" index="0" speed="12.76" length="5.28" width="3.50" shape="-33.20,16.31 -35.88,11.76"/>
    </edge>
    <edge id=":rW_3" function="internal">
        <lane id=":rW_3_0" index="0" speed="17.35" length="33.75" width="3.50" shape="-33.20,16.31 -36.11,8.16 -37.08,0.00 -36.11,-8.16 -33.20,-16.31"/>
    </edge>
    <edge id=":rW_6" function="internal">
        <lane id=":rW_6_0" index="0" speed="12.76" length="19.56" width="3.50" shape="-35.88,11.76 -36.95,9.94 -41.28,5.39 -46.18,2.66 -51.66,1.75"/>
    </edge>
    <edge id=":rW_4" function="internal">
        <lane id=":rW_4_0" index="0" speed="11.36" length="19.53" width="3.50" shape="-51.66,-5.25 -47.24,-5.95 -43.33,-8.06 -39.91,-11.57 -36.99,-16.49"/>
        <lane id=":rW_4_1" index="1" speed="12.76" length="24.84" width="3.50" shape="-51.66,-1.75 -46.18,-2.66 -41.28,-5.39 -36.95,-9.94 -33.20,-16.31"/>
    </edge>

    <edge id="E_in" from="oE" to="rE" priority="1">
        <lane id="E_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="111.66,5.25 51.66,5.25"/>
        <lane id="E_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="111.66,1.75 51.66,1.75"/>
    </edge>
    <edge id="E_out" from="rE" to="oE" priority="1">
        <lane id="E_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="51.66,-5.25 111.66,-5.25"/>
        <lane id="E_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="51.66,-1.75 111.66,-1.75"/>
    </edge>
    <edge id="N_in" from="oN" to="rN" priority="1">
        <lane id="N_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-5.25,111.66 -5.25,51.66"/>
        <lane id="N_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-1.75,111.66 -1.75,51.66"/>
    </edge>
    <edge id="N_out" from="rN" to="oN" priority="1">
        <lane id="N_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="5.25,51.66 5.25,111.66"/>
        <lane id="N_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="1.75,51.66 1.75,111.66"/>
    </edge>
    <edge id="S_in" from="oS" to="rS" priority="1">
        <lane id="S_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="5.25,-111.66 5.25,-51.66"/>
        <lane id="S_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="1.75,-111.66 1.75,-51.66"/>
    </edge>
    <edge id="S_out" from="rS" to="oS" priority="1">
        <lane id="S_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-5.25,-51.66 -5.25,-111.66"/>
        <lane id="S_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-1.75,-51.66 -1.75,-111.66"/>
    </edge>
    <edge id="W_in" from="oW" to="rW" priority="1">
        <lane id="W_in_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-111.66,-5.25 -51.66,-5.25"/>
        <lane id="W_in_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-111.66,-1.75 -51.66,-1.75"/>
    </edge>
    <edge id="W_out" from="rW" to="oW" priority="1">
        <lane id="W_out_0" index="0" speed="22.22" length="60.00" width="3.50" shape="-51.66,5.25 -111.66,5.25"/>
        <lane id="W_out_1" index="1" speed="22.22" length="60.00" width="3.50" shape="-51.66,1.75 -111.66,1.75"/>
    </edge>
    <edge id="rE2rN" from="rE" to="rN" priority="2" spreadType="center" shape="38.75,0.00 38.70,2.03 38.54,4.05 38.27,6.06 37.90,8.06 37.43,10.03 36.85,11.97 36.18,13.89 35.40,15.76 34.53,17.59 33.56,19.38 32.50,21.10 31.35,22.78 30.11,24.39 28.80,25.93 27.40,27.40 25.93,28.80 24.39,30.11 22.78,31.35 21.10,32.50 19.38,33.56 17.59,34.53 15.76,35.40 13.89,36.18 11.97,36.85 10.03,37.43 8.06,37.90 6.06,38.27 4.05,38.54 2.03,38.70 0.00,38.75">
        <lane id="rE2rN_0" index="0" speed="22.22" length="26.99" width="3.50" shape="36.99,16.49 36.09,18.38 35.08,20.26 33.97,22.05 32.77,23.81 31.47,25.49 30.10,27.10 28.64,28.64 27.10,30.10 25.49,31.47 23.81,32.77 22.05,33.97 20.26,35.08 18.38,36.09 16.49,36.99"/>
        <lane id="rE2rN_1" index="1" speed="22.22" length="26.99" width="3.50" shape="33.20,16.31 32.97,16.80 32.04,18.50 31.03,20.15 29.93,21.75 28.75,23.29 27.50,24.76 26.16,26.16 24.76,27.50 23.29,28.75 21.75,29.93 20.15,31.03 18.50,32.04 16.80,32.97 16.31,33.20"/>
    </edge>
    <edge id="rN2rW" from="rN" to="rW" priority="2" spreadType="center" shape="0.00,38.75 -2.03,38.70 -4.05,38.54 -6.06,38.27 -8.06,37.90 -10.03,37.43 -11.97,36.85 -13.89,36.18 -15.76,35.40 -17.59,34.53 -19.38,33.56 -21.10,32.50 -22.78,31.35 -24.39,30.11 -25.93,28.80 -27.40,27.40 -28.80,25.93 -30.11,24.39 -31.35,22.78 -32.50,21.10 -33.56,19.38 -34.53,17.59 -35.40,15.76 -36.18,13.89 -36.85,11.97 -37.43,10.03 -37.90,8.06 -38.27,6.06 -38.54,4.05 -38.70,2.03 -38.75,0.00">
        <lane id="rN2rW_0" index="0" speed="22.22" length="26.99" width="3.50" shape="-16.49,36.99 -18.38,36.09 -20.26,35.08 -22.05,33.97 -23.81,32.77 -25.49,31.47 -27.10,30.10 -28.64,28.64 -30.10,27.10 -31.47,25.49 -32.77,23.81 -33.97,22.05 -35.08,20.26 -36.09,18.38 -36.99,16.49"/>
        <lane id="rN2rW_1" index="1" speed="22.22" length="26.99" width="3.50" shape="-16.31,33.20 -16.80,32.97 -18.50,32.04 -20.15,31.03 -21.75,29.93 -23.29,28.75 -24.76,27.50 -26.16,26.16 -27.50,24.76 -28.75,23.29 -29.93,21.75 -31.03,20.15 -32.04,18.50 -32.97,16.80 -33.20,16.31"/>
    </edge>
    <edge id="rS2rE" from="rS" to="rE" priority="2" spreadType="center" shape="0.00,-38.75 2.03,-38.70 4.05,-38.54 6.06,-38.27 8.06,-37.90 10.03,-37.43 11.97,-36.85 13.89,-36.18 15.76,-35.40 17.59,-34.53 19.38,-33.56 21.10,-32.50 22.78,-31.35 24.39,-30.11 25.93,-28.80 27.40,-27.40 28.80,-25.93 30.11,-24.39 31.35,-22.78 32.50,-21.10 33.56,-19.38 34.53,-17.59 35.40,-15.76 36.18,-13.89 36.85,-11.97 37.43,-10.03 37.90,-8.06 38.27,-6.06 38.54,-4.05 38.70,-2.03 38.75,0.00">
        <lane id="rS2rE_0" index="0" speed="22.22" length="26.99" width="3.50" shape="16.49,-36.99 18.38,-36.09 20.26,-35.08 22.05,-33.97 23.81,-32.77 25.49,-31.47 27.10,-30.10 28.64,-28.64 30.10,-27.10 31.47,-25.49 32.77,-23.81 33.97,-22.05 35.08,-20.26 36.09,-18.38 36.99,-16.49"/>
        <lane id="rS2rE_1" index="1" speed="22.22" length="26.99" width="3.50" shape="16.31,-33.20 16.80,-32.97 18.50,-32.04 20.15,-31.03 21.75,-29.93 23.29,-28.75 24.76,-27.50 26.16,-26.16 27.50,-24.76 28.75,-23.29 29.93,-21.75 31.03,-20.15 32.04,-18.50 32.97,-16.80 33.20,-16.31"/>
    </edge>
    <edge id="rW2rS" from="rW" to="rS" priority="2" spreadType="center" shape="-38.75,0.00 -38.70,-2.03 -38.54,-4.05 -38.27,-6.06 -37.90,-8.06 -37.43,-10.03 -36.85,-11.97 -36.18,-13.89 -35.40,-15.76 -34.53,-17.59 -33.56,-19.38 -32.50,-21.10 -31.35,-22.78 -30.11,-24.39 -28.80,-25.93 -27.40,-27.40 -25.93,-28.80 -24.39,-30.11 -22.78,-31.35 -21.10,-32.50 -19.38,-33.56 -17.59,-34.53 -15.76,-35.40 -13.89,-36.18 -11.97,-36.85 -10.03,-37.43 -8.06,-37.90 -6.06,-38.27 -4.05,-38.54 -2.03,-38.70 0.00,-38.75">
        <lane id="rW2rS_0" index="0" speed="22.22" length="26.99" width="3.50" shape="-36.99,-16.49 -36.09,-18.38 -35.08,-20.26 -33.97,-22.05 -32.77,-23.81 -31.47,-25.49 -30.10,-27.10 -28.64,-28.64 -27.10,-30.10 -25.49,-31.47 -23.81,-32.77 -22.05,-33.97 -20.26,-35.08 -18.38,-36.09 -16.49,-36.99"/>
        <lane id="rW2rS_1" index="1" speed="22.22" length="26.99" width="3.50" shape="-33.20,-16.31 -32.97,-16.80 -32.04,-18.50 -31.03,-20.15 -29.93,-21.75 -28.75,-23.29 -27.50,-24.76 -26.16,-26.16 -24.76,-27.50 -23.29,-28.75 -21.75,-29.93 -20.15,-31.03 -18.50,-32.04 -16.80,-32.97 -16.31,-33.20"/>
    </edge>

    <junction id="oE" type="dead_end" x="111.66" y="0.00" incLanes="E_out_0 E_out_1" intLanes="" shape="111.66,0.00 111.66,-7.00 111.66,0.00"/>
    <junction id="oN" type="dead_end" x="0.00" y="111.66" incLanes="N_out_0 N_out_1" intLanes="" shape="0.00,111.66 7.00,111.66 0.00,111.66"/>
    <junction id="oS" type="dead_end" x="0.00" y="-111.66" incLanes="S_out_0 S_out_1" intLanes="" shape="0.00,-111.66 -7.00,-111.66 0.00,-111.66"/>
    <junction id="oW" type="dead_end" x="-111.66" y="0.00" incLanes="W_out_0 W_out_1" intLanes="" shape="-111.66,0.00 -111.66,7.00 -111.66,0.00"/>
    <junction id="rE" type="priority" x="38.75" y="0.00" incLanes="E_in_0 E_in_1 rS2rE_0 rS2rE_1" intLanes=":rE_0_0 :rE_0_1 :rE_2_0 :rE_3_0 :rE_6_0 :rE_5_0" shape="51.66,7.00 51.66,-7.00 48.85,-7.27 46.32,-8.06 44.05,-9.39 42.05,-11.25 40.32,-13.65 38.85,-16.57 31.29,-16.23 33.73,-10.82 35.20,-5.41 35.68,-0.00 35.20,5.41 33.73,10.82 31.29,16.23 38.85,16.57 40.32,13.65 42.05,11.25 44.05,9.39 46.32,8.06 48.85,7.27" radius="10.00">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="rN" type="priority" x="0.00" y="38.75" incLanes="N_in_0 N_in_1 rE2rN_0 rE2rN_1" intLanes=":rN_0_0 :rN_0_1 :rN_2_0 :rN_3_0 :rN_6_0 :rN_5_0" shape="-7.00,51.66 7.00,51.66 7.27,48.85 8.06,46.32 9.39,44.05 11.25,42.05 13.65,40.32 16.57,38.85 16.23,31.29 10.82,33.73 5.41,35.20 0.00,35.68 -5.41,35.20 -10.82,33.73 -16.23,31.29 -16.57,38.85 -13.65,40.32 -11.25,42.05 -9.39,44.05 -8.06,46.32 -7.27,48.85" radius="10.00">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="rS" type="priority" x="0.00" y="-38.75" incLanes="S_in_0 S_in_1 rW2rS_0 rW2rS_1" intLanes=":rS_0_0 :rS_0_1 :rS_2_0 :rS_3_0 :rS_6_0 :rS_5_0" shape="16.23,-31.29 16.57,-38.85 13.65,-40.32 11.25,-42.05 9.39,-44.05 8.06,-46.32 7.27,-48.85 7.00,-51.66 -7.00,-51.66 -7.27,-48.85 -8.06,-46.32 -9.39,-44.05 -11.25,-42.05 -13.65,-40.32 -16.57,-38.85 -16.23,-31.29 -10.82,-33.73 -5.41,-35.20 -0.00,-35.68 5.41,-35.20 10.82,-33.73" radius="10.00">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="rW" type="priority" x="-38.75" y="0.00" incLanes="rN2rW_0 rN2rW_1 W_in_0 W_in_1" intLanes=":rW_0_0 :rW_1_0 :rW_6_0 :rW_3_0 :rW_4_0 :rW_4_1" shape="-38.85,16.57 -31.29,16.23 -33.73,10.82 -35.20,5.41 -35.68,0.00 -35.20,-5.41 -33.73,-10.82 -31.29,-16.23 -38.85,-16.57 -40.32,-13.65 -42.05,-11.25 -44.05,-9.39 -46.32,-8.06 -48.85,-7.27 -51.66,-7.00 -51.66,7.00 -48.85,7.27 -46.32,8.06 -44.05,9.39 -42.05,11.25 -40.32,13.65" radius="10.00">
        <request index="0" response="000000" foes="000000" cont="0"/>
        <request index="1" response="000000" foes="110100" cont="0"/>
        <request index="2" response="000010" foes="000010" cont="1"/>
        <request index="3" response="000000" foes="100000" cont="0"/>
        <request index="4" response="000010" foes="000010" cont="0"/>
        <request index="5" response="001010" foes="001010" cont="0"/>
    </junction>

    <junction id=":rE_6_0" type="internal" x="35.88" y="-11.76" incLanes=":rE_4_0 rS2rE_0" intLanes=":rE_3_0"/>
    <junction id=":rN_6_0" type="internal" x="11.76" y="35.88" incLanes=":rN_4_0 rE2rN_0" intLanes=":rN_3_0"/>
    <junction id=":rS_6_0" type="internal" x="-11.76" y="-35.88" incLanes=":rS_4_0 rW2rS_0" intLanes=":rS_3_0"/>
    <junction id=":rW_6_0" type="internal" x="-35.88" y="11.76" incLanes=":rW_2_0 rN2rW_0" intLanes=":rW_1_0"/>

    <connection from="E_in" to="rE2rN" fromLane="0" toLane="0" via=":rE_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="E_in" to="rE2rN" fromLane="1" toLane="1" via=":rE_0_1" dir="r" state="m" visibility="9.00"/>
    <connection from="N_in" to="rN2rW" fromLane="0" toLane="0" via=":rN_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="N_in" to="rN2rW" fromLane="1" toLane="1" via=":rN_0_1" dir="r" state="m" visibility="9.00"/>
    <connection from="S_in" to="rS2rE" fromLane="0" toLane="0" via=":rS_0_0" dir="r" state="m" visibility="9.00"/>
    <connection from="S_in" to="rS2rE" fromLane="1" toLane="1" via=":rS_0_1" dir="r" state="m" visibility="9.00"/>
    <connection from="W_in" to="rW2rS" fromLane="0" toLane="0" via=":rW_4_0" dir="r" state="m" visibility="9.00"/>
    <connection from="W_in" to="rW2rS" fromLane="1" toLane="1" via=":rW_4_1" dir="r" state="m" visibility="9.00"/>
    <connection from="rE2rN" to="N_out" fromLane="0" toLane="0" via=":rN_2_0" dir="r" state="M"/>
    <connection from="rE2rN" to="rN2rW" fromLane="0" toLane="0" via=":rN_3_0" dir="s" state="M"/>
    <connection from="rE2rN" to="N_out" fromLane="1" toLane="1" via=":rN_4_0" dir="r" state="m"/>
    <connection from="rE2rN" to="rN2rW" fromLane="1" toLane="1" via=":rN_5_0" dir="s" state="M"/>
    <connection from="rN2rW" to="W_out" fromLane="0" toLane="0" via=":rW_0_0" dir="r" state="M"/>
    <connection from="rN2rW" to="rW2rS" fromLane="0" toLane="0" via=":rW_1_0" dir="s" state="M"/>
    <connection from="rN2rW" to="W_out" fromLane="1" toLane="1" via=":rW_2_0" dir="r" state="m"/>
    <connection from="rN2rW" to="rW2rS" fromLane="1" toLane="1" via=":rW_3_0" dir="s" state="M"/>
    <connection from="rS2rE" to="E_out" fromLane="0" toLane="0" via=":rE_2_0" dir="r" state="M"/>
    <connection from="rS2rE" to="rE2rN" fromLane="0" toLane="0" via=":rE_3_0" dir="s" state="M"/>
    <connection from="rS2rE" to="E_out" fromLane="1" toLane="1" via=":rE_4_0" dir="r" state="m"/>
    <connection from="rS2rE" to="rE2rN" fromLane="1" toLane="1" via=":rE_5_0" dir="s" state="M"/>
    <connection from="rW2rS" to="S_out" fromLane="0" toLane="0" via=":rS_2_0" dir="r" state="M"/>
    <connection from="rW2rS" to="rS2rE" fromLane="0" toLane="0" via=":rS_3_0" dir="s" state="M"/>
    <connection from="rW2rS" to="S_out" fromLane="1" toLane="1" via=":rS_4_0" dir="r" state="m"/>
    <connection from="rW2rS" to="rS2rE" fromLane="1" toLane="1" via=":rS_5_0" dir="s" state="M"/>

    <connection from=":rE_0" to="rE2rN" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rE_0" to="rE2rN" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":rE_2" to="E_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rE_3" to="rE2rN" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":rE_4" to="E_out" fromLane="0" toLane="1" via=":rE_6_0" dir="r" state="m"/>
    <connection from=":rE_6" to="E_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":rE_5" to="rE2rN" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":rN_0" to="rN2rW" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rN_0" to="rN2rW" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":rN_2" to="N_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rN_3" to="rN2rW" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":rN_4" to="N_out" fromLane="0" toLane="1" via=":rN_6_0" dir="r" state="m"/>
    <connection from=":rN_6" to="N_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":rN_5" to="rN2rW" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":rS_0" to="rS2rE" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rS_0" to="rS2rE" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":rS_2" to="S_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rS_3" to="rS2rE" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":rS_4" to="S_out" fromLane="0" toLane="1" via=":rS_6_0" dir="r" state="m"/>
    <connection from=":rS_6" to="S_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":rS_5" to="rS2rE" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":rW_0" to="W_out" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rW_1" to="rW2rS" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":rW_2" to="W_out" fromLane="0" toLane="1" via=":rW_6_0" dir="r" state="m"/>
    <connection from=":rW_6" to="W_out" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":rW_3" to="rW2rS" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":rW_4" to="rW2rS" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":rW_4" to="rW2rS" fromLane="1" toLane="1" dir="r" state="M"/>

    <roundabout nodes="rE rN rS rW" edges="rE2rN rN2rW rS2rE rW2rS"/>

</net>
