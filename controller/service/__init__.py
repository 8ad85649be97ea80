"""The deployed service, real-time path: `HoistService` (read -> update(t_ns, periods) -> enforce limits ->
write around the fused step and the interlock), its ports (Measurement, ServiceIO), the CAN I/O, the
telemetry tap and `hoistctl run`."""
