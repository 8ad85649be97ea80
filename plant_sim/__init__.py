"""Physics of the double-rope hoist: profile, statics, Galerkin rope model, suspension, MRD, driver, disturbances, simulation engine."""
