"""The device's subcommands: profile, pair, measure, evaluate, calibrate (each exposes `register`)."""
