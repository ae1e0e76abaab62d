"""The real-time side of rotorsense: clocks, ring buffers, safety, the compiled loop and its CLIs."""
