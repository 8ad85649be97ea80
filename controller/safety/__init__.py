"""The safety function, real-time path: the interlock (states, reasons, latching), input and I/O health
monitoring, and the fsynced event log."""
