"""Offline study (never imported by the real-time path): the compiled closed loop, the MRD strategies
for the simulator, the paper reproduction, its report and the output-feedback study."""
