"""The simulator: RK4 engine, passive strategies, performance indices, load cases, disturbance sets,
calibration, optimised passive damping search, model validation and result output."""
