"""`NetworkLink`: a link that delivers what an arrival schedule says (lost,
jittered and reordered messages), in place of Drake's fixed
`DiscreteTimeDelay` on the links that need it.

Drake has no variable delay line.  This one keeps, as discrete state, a ring
of the messages sent at the last `depth` communication instants and the
send period of the one the receiver holds (the visible index).  At each
instant t_k = k·h it stores the message sampled then (the input's value
just before t_k, as `DiscreteTimeDelay` does) in slot k mod depth and makes
`held[k]` visible; the output is that slot of the ring until t_{k+1}.  The
ring is deep enough (`drakesync.schedule.ring_depth`) that a held message is
never overwritten while held; before t = 0 every slot holds the initial
message and the visible index is INITIAL (−1).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, EventStatus, LeafSystem


class NetworkLink(LeafSystem):
    """A scheduled link: `held` (n_periods,) the send period held at each
    period (INITIAL = −1 for the initial message), messages of `size`
    numbers, communication period `period` (s).

    .. pydrake_system::

        name: link j->i
        input_ports:
        - message
        output_ports:
        - held_message
    """

    def __init__(self, *, held: np.ndarray, period: float, size: int, depth: int):
        super().__init__()
        self._held = np.asarray(held, dtype=np.int64)
        self._period, self._size, self._depth = period, size, depth
        self._input = self.DeclareVectorInputPort("message", size)
        self._ring = self.DeclareDiscreteState(depth * size)
        self._visible = self.DeclareDiscreteState(np.array([-1.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self._output = self.DeclareVectorOutputPort(
            "held_message", size, self._calc_output,
            prerequisites_of_calc={self.discrete_state_ticket(self._ring),
                                   self.discrete_state_ticket(self._visible)})

    def get_input_port(self):
        return self._input

    def get_output_port(self):
        return self._output

    def fill(self, context: Context, message: np.ndarray) -> None:
        """Before t = 0: every slot holds `message`, the initial one held."""
        context.SetDiscreteState(self._ring, np.tile(message, self._depth))
        context.SetDiscreteState(self._visible, np.array([-1.0]))

    def _update(self, context: Context, state) -> EventStatus:
        k = round(context.get_time() / self._period)
        if k >= len(self._held):
            raise RuntimeError(f"{self.get_name()}: the arrival schedule ends at period"
                               f" {len(self._held) - 1} (t = {context.get_time():g} s)")
        slot = (k % self._depth) * self._size
        ring = state.get_mutable_vector(self._ring).get_mutable_value()
        ring[slot:slot + self._size] = self._input.Eval(context)
        state.get_mutable_vector(self._visible).SetAtIndex(0, float(self._held[k]))
        return EventStatus.Succeeded()

    def _calc_output(self, context: Context, output: BasicVector) -> None:
        slot = (int(context.get_discrete_state(self._visible).GetAtIndex(0)) % self._depth) * self._size
        output.SetFromVector(context.get_discrete_state(self._ring).value()[slot:slot + self._size])
