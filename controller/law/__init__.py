"""The control law, real-time path: control-oriented model, BLF / SMC / feedthrough laws, attainable
set, projection, allocation, bounded inverse, driver prediction, the Kalman observer and the fused
compiled control step the service calls once per period. Imports nothing offline."""
