<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on loopback only, for vs3d's tests, examples and CI: every socket on
     127.0.0.1, no multicast at all (discovery by unicast to the peer 127.0.0.1, one port pair
     per participant index). Pass it with CYCLONEDDS_URI=file://$PWD/ros2/loopback.xml;
     vs3d never sets or overrides CYCLONEDDS_URI itself. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface address="127.0.0.1"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
