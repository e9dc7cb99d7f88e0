"""The reset-free loop and its pieces: QD in imagination, candidate buffer, resets, counters."""
