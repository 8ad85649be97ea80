"""Transport adapters: CAN codecs and bus handling, Zenoh telemetry, sd_notify. No physics."""
