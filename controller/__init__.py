"""The hoist tension controller. Real-time path (the 500 Hz service and what it loads): `law`, `safety`,
`runtime`, `service`, and `config`. Offline: `study` (paper reproduction, closed-loop studies), `ops`
(operator tools), `bench` (demo, soak, HIL harness, fault matrix) and the `hoistctl` CLI (`cli`).
docs/architecture.md gives the tree and the import rules (enforced by tests/test_layering.py)."""
