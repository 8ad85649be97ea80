"""Zenoh telemetry adapter: non-blocking state handoff, decimated state stream, reliable events,
status queryable and liveliness token. No physics; see docs/telemetry.md."""
from io_adapters.telemetry.auth import Signer, Verifier, load_key
from io_adapters.telemetry.config import AuthOptions, EndpointError, TlsOptions, zenoh_config
from io_adapters.telemetry.codec import (EVENT_SCHEMA, FIELD_INDEX, STATE_FIELDS, STATE_SCHEMA, StateEncoder, decode_event, decode_state,
                    encode_event, encode_state, json_safe, new_record,
                    state_encoding)
from io_adapters.telemetry.publisher import TelemetryPublisher, key_prefix
from io_adapters.telemetry.slot import Slot

__all__ = ["Signer", "Verifier", "load_key", "EndpointError", "TlsOptions", "AuthOptions", "zenoh_config", "Slot", "TelemetryPublisher", "key_prefix",
           "STATE_FIELDS", "FIELD_INDEX", "STATE_SCHEMA", "EVENT_SCHEMA", "StateEncoder", "new_record", "encode_state",
           "decode_state", "encode_event", "decode_event", "state_encoding", "json_safe"]
