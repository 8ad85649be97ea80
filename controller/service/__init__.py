"""The deployed service, real-time path: `HoistService` (read -> update -> enforce limits -> write around
the fused step and the interlock), its ports, the CAN I/O, the telemetry tap and `hoistctl run`."""
