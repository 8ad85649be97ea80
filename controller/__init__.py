"""Control pipeline, safety interlocks and the real-time service runtime (later issues); the hoistctl CLI."""
