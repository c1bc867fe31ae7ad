"""drakesync: networks of robot manipulators that synchronise over delayed
links (Bouteraa et al. 2011) as Drake Diagrams.

Start from `drakesync.scenario.load_scenario`, `drakesync.diagram.build_network`
and `drakesync.simulate.simulate`; the command line is `drakesync` (cli.py).
"""
