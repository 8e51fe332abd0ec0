<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,100.00,0.00" origBoundary="0.00,0.00,100.00,0.00" projParameter="!"/>

    <edge id="road" from="A" to="B" priority="-1">
        <lane id="road_0" index="0" speed="22.22" length="100.00" width="3.50" shape="0.00,-5.25 100.00,-5.25"/>
        <lane id="road_1" index="1" speed="22.22" length="100.00" width="3.50" shape="0.00,-1.75 100.00,-1.75"/>
    </edge>

    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-7.00"/>
    <junction id="B" type="dead_end" x="100.00" y="0.00" incLanes="road_0 road_1" intLanes="" shape="100.00,-7.00 100.00,0.00"/>

</net>
