"""A robot network composed from parts in SSP 1.0: one FMU per robot, one
for the network and one for the external torques (`export_ssp`), and a
robot alone (`export_robot_fmu`).

    parts          the FMU kinds' variables and C data (robot, network, torques)
    build          compiles a part into a self-contained FMI 2 or 3 FMU
    archive        SystemStructure.ssd, the .ssv parameter sets, the .ssp
    diagram_robot  a robot as its Drake Diagram (pythonfmu and the Diagram
                   FMU's C wrapper), the same variables
    reference      NAME_ref.csv / .opt / ReadMe.txt for `export-fmu --reference`

fmu/README.md ("Co-simulation robot by robot") says what each part
delivers at a communication point and why the composed run is the
monolithic one; docs/specification.md defines that run.
"""

from drakesync.fmu.ssp.archive import export_ssp
from drakesync.fmu.ssp.build import export_robot_fmu

__all__ = ["export_robot_fmu", "export_ssp"]
