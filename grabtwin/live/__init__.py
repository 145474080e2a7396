"""The onboard live runtime: the UDP stream contract (docs/spec/live-stream.md),
the crash-safe recording, and `grabtwin stream`, which plays a log as the
machine would."""
