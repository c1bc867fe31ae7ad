"""The old name of `drakesync.random_networks` (kept so that
`from drakesync.scenarios import random_network` keeps working)."""

from drakesync.random_networks import random_graph, random_network

__all__ = ["random_graph", "random_network"]
