<?xml version="1.0" encoding="UTF-8" ?>
<!--
  fastdds_loopback.xml: Fast DDS profile that keeps the DDS traffic of viscobeam_ros's tests, CI
  and demo on the loopback interface (ROS 2 Jazzy: rmw_fastrtps_cpp 8.4, Fast DDS 2.14).

  Used ONLY through the environment, never forced on users (robot networks need normal
  discovery); test/conftest.py, .ci/run and the demo launcher set

      FASTRTPS_DEFAULT_PROFILES_FILE=<this file>     (the only name Fast DDS 2.x reads)
      ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST        (the project's rule for every rclpy process)

  What it does: one UDPv4 transport restricted to 127.0.0.1 (listening and sending sockets)
  plus shared memory, no builtin transports, unicast discovery on 127.0.0.1 only (no
  multicast locator, initial peers 127.0.0.1): every receiving socket is on 127.0.0.1.

  What it cannot do: with LOCALHOST, rmw_fastrtps turns the builtin transports off and
  appends, in code after reading this file, its own shared-memory transport and a UDPv4
  transport without an interface allowlist (maxInitialPeersRange 32).  Fast DDS opens for
  that transport two send-only sockets, 0.0.0.0:<ephemeral> and <external address>:
  <ephemeral>.  An allowlist here applies only to the descriptors of this file, and
  FASTDDS_BUILTIN_TRANSPORTS is not read once the builtin transports are off, so no setting
  removes them.  They take datagrams from other hosts but Fast DDS never reads them: a test
  with another host in a network namespace shows nothing from it reaches the nodes, and that
  without this file a participant there is heard.  docs/simulator.md, section "Domains";
  test/e2e/test_dds_loopback.py.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <!-- UDPv4 on the loopback interface only: sockets bound to 127.0.0.1, not 0.0.0.0 or
           the external address (<interfaces><allowlist> is the Fast DDS 2.14 syntax). -->
      <transport_descriptor>
        <transport_id>udpv4_loopback</transport_id>
        <type>UDPv4</type>
        <!-- The initial peer 127.0.0.1 is probed on the well-known ports of participant ids
             0..31 (the value rmw_fastrtps uses for LOCALHOST; Fast DDS's default is 4, with
             which a fifth process on one domain may never be found). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaces>
          <allowlist>
            <interface name="127.0.0.1"/>
          </allowlist>
        </interfaces>
      </transport_descriptor>
      <!-- Shared memory: no socket at all; user data between processes of this host. -->
      <transport_descriptor>
        <transport_id>shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>

    <!-- is_default_profile="true" is required: rmw_fastrtps creates every participant from
         the default participant profile. -->
    <participant profile_name="viscobeam_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udpv4_loopback</transport_id>
          <transport_id>shm</transport_id>
        </userTransports>
        <!-- Otherwise Fast DDS also registers its builtin UDPv4 transport on every interface. -->
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- An explicit unicast discovery locator: no multicast discovery socket. -->
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <!-- Without multicast, participants find each other through their initial peers. -->
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
