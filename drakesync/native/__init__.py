"""The native engine: the whole network's closed loop as C generated from the
scenario, compiled once (cached) and run in one call.

Modules: `dynamics` (an arm's recursive dynamics over numeric tables from
its MultibodyPlant, shared with the exact engine), `codegen` (each arm
model's M(q) and bias terms, those recursions traced into C), `core.c` (the closed loop: controllers
(4)-(7), (28)-(29), message rings, integrator, logging; shaped for an FMU:
one state struct, ds_step_to, state copy in and out), `build` (the system C
compiler, the cache), `engine` (`NATIVE`, the engine object, and the ctypes
runner `Simulation`).
docs/native.md describes the integrator, its accuracy and speed.
"""

from drakesync.native.engine import NATIVE, NativeEngine, Simulation, program

__all__ = ["NATIVE", "NativeEngine", "Simulation", "program"]
