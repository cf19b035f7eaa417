"""Solving a plan's windows on the local devices, fast.

- `engine`: `Engine.solve_window`, the whole pass over a window's points (pilot, primary,
  stiff fallback), and the typed results it hands on (`TileData`, `TileStats`).
- `kernels`: the compiled batch kernels and their typed lane arguments, and the device queue.
- `batching`: a point function as a batch kernel, `map` on CPU devices, `vmap` elsewhere.
- `pools`: the host side of lane refill, chunk by chunk, for the pair and the pilot.
- `devices`: which devices a sweep runs on.
- `compilation_cache`, `kernel_store`: compiled and traced kernels kept across processes.
"""
