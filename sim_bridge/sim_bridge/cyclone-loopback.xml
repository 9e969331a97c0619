<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS pinned to loopback (shared/reference/ros2_over_dds.md §3). Each knob covers a
     different start order against RustDDS (ros2-client) peers; keep all four:
     loopback interface, no multicast, participant index auto (well-known unicast ports that
     RustDDS's localhost SPDP reaches), and an explicit 127.0.0.1 peer. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
