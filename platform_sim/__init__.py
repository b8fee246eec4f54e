"""Plant side of the servo emulator: platform models, emulated drives and the plant node."""
