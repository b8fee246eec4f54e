"""Controller side of the servo emulator: references, feedback and the SMC and PDF control laws."""
