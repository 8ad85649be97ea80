"""Operator tools (not real-time): the live monitor, the MCAP recorder and its plots, the event-log CLI
and the telemetry client they share."""
