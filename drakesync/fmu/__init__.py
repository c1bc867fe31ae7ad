"""The Diagram FMU: a scenario's Drake Diagram as an FMI 2.0 / 3.0
co-simulation unit.

- `export` (`export_fmu`): builds the FMU (pythonfmu / pythonfmu3 around the
  slave scripts in `slave/`, package data), finished by `description`
  (model description, documentation) and `binary` (drakesync's C wrapper);
- `variables`: the variable table and spec (shared with the native FMU);
- `runtime` (`NetworkRuntime`): what runs inside the FMU.
"""
