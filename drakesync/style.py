"""Colours and line styles of every picture, in one place.

Each robot keeps its colour everywhere: in plots, in the 3-D scene and in
the animation (matplotlib's tab10 as r, g, b in 0..1).  Delays and robot
pairs get colours no robot has.
"""

ROBOT_COLORS = ((0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173),
                (0.839, 0.153, 0.157), (0.580, 0.404, 0.741), (0.549, 0.337, 0.294),
                (0.890, 0.467, 0.761), (0.498, 0.498, 0.498), (0.737, 0.741, 0.133),
                (0.090, 0.745, 0.812))
DESIRED_STYLE = dict(color="k", linestyle="--", linewidth=1.2)
DIVERGED_STYLE = dict(color="#d62728", linestyle=":", linewidth=1.5)
DELAY_COLORS = ("#222222", "#d62728", "#9467bd", "#8c564b", "#17becf")
PAIR_COLORS = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def robot_color(robot_index: int) -> tuple[float, float, float]:
    """Robot i's colour (0-based index; r, g, b in 0..1), cycling through ten."""
    return ROBOT_COLORS[robot_index % len(ROBOT_COLORS)]
