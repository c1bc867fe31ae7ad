"""The FMUs: a scenario's network as an FMI 2.0 / 3.0 co-simulation unit.

- `export` (`export_fmu`): the Diagram FMU (pythonfmu / pythonfmu3 around
  the slave scripts in `slave/`, package data), finished by `description`
  (model description, documentation) and `binary` (drakesync's C wrapper;
  the FMI headers' functions and the platform folders, for both FMUs);
- `native` (`export_native_fmu`): the self-contained FMU, the native
  engine's C with the FMI glue of `c/`;
- `variables`: the variable table and the typed spec (`FmuSpec`) both
  FMUs share; the names a user sees come from `drakesync.network`;
- `runtime` (`NetworkRuntime`): what runs inside the Diagram FMU.
"""
