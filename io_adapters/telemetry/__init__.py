"""Zenoh telemetry adapter: non-blocking state handoff, decimated state stream, reliable events,
status queryable and liveliness token. No physics; see docs/telemetry.md."""
from .config import EndpointError, zenoh_config
from .codec import (EVENT_SCHEMA, STATE_FIELDS, STATE_SCHEMA, decode_event, decode_state, encode_event,
                    encode_state, state_encoding)
from .publisher import TelemetryPublisher, key_prefix
from .slot import Slot

__all__ = ["EndpointError", "zenoh_config", "Slot", "TelemetryPublisher", "key_prefix", "STATE_FIELDS",
           "STATE_SCHEMA", "EVENT_SCHEMA", "encode_state", "decode_state", "encode_event", "decode_event",
           "state_encoding"]
