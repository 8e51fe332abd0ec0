<edges>
  <edge id="road" from="A" to="B" numLanes="2" speed="22.22" width="3.5"/>
</edges>
