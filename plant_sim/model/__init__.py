"""The physics (shared with the controller's compiled kernels): hoisting profile, static load sharing, the
Galerkin rope + suspension + conveyance model, the MRD forward model, the current driver and the
disturbance channels."""
