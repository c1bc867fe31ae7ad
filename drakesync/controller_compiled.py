"""The synchronisation controller of one robot from Drake's C++ systems.

`CompiledSyncController` computes what `drakesync.controller.SyncController`
computes, eqs. (4)-(7) and (28)-(29), with the same ports, but it is a
`Diagram` of Drake primitives, so no Python runs while it is simulated.  The
controller is linear in its inputs u: with the integral states z = [z1, z2]

    ż      = B u        ż1 = q − q_d,  ż2 = e2                  (4)-(6)
    v̇_des  = C z + D u                                          (7)

Only the robot's own links enter its matrices (sparse coupling: a few n×n
blocks per incoming link, never an N-wide matrix).  Few leaf systems, because
every leaf context is memory that each derivative evaluation walks through
(README: "Why the cost per robot grows with N").

Sampled wiring (τ > 0), four leaves:

    state ─┬─▶ [q_select] Demultiplexer ────────────────────────▶ q
           │
           └─▶ [inputs] ──▶ [controller] LinearSystem ──▶ [outputs] ──▶ vdot_desired
    q_d, qd_dot, qd_ddot ─▶   Multiplexer   state z1, z2           ├──▶ e2
    robotJ.message ───────▶                 y = [v̇_des, e2, q, e2] └──▶ message
    own_history S ────────▶  (`paper` model only)

Direct wiring (τ = 0): e2 must not depend on a neighbour's e2 (or the loop
through the neighbours would be algebraic), so it has its own path:

    state ─┬─▶ [q_select] ──────────────────────────────────────▶ q
           ├─▶ [positions] ──▶ [e2_gain] ──▶ [e2_outputs] ─┬────▶ e2
    robotJ.q ─▶ Multiplexer    y = [e2, q, e2]             └────▶ message
           └─▶ [inputs] ──▶ [controller] LinearSystem ──────────▶ vdot_desired
    q_d, qd_dot, qd_ddot, robotJ.q, robotJ.e2 ─▶   (e2 recomputed from q, q_j)

In both, `q` depends on `state` only, as in `SyncController`.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LinearSystem, Multiplexer

from drakesync.network import (
    DESIRED_SIGNALS,
    E2_PORT,
    MESSAGE_PORT,
    Q_PORT,
    STATE_PORT,
    VDOT_DESIRED_PORT,
    Network,
    neighbor_port_name,
    own_history_port_name,
)
from drakesync.scenario import DelayModel

# A term of a sum over stacked inputs: (input name, first element, n×n gain);
# the term's value is gain · u[input][first : first + n].  The input name
# OWN_E2 stands for the robot's own e2 (the e2 terms themselves).
Term = tuple[str, int, np.ndarray]
OWN_E2 = E2_PORT


class _Stack:
    """Layout of a stacked (multiplexed) vector: named blocks in order."""

    def __init__(self, blocks: dict[str, int]):
        self.sizes = list(blocks.values())
        self.keys = list(blocks)
        self.offsets = dict(zip(self.keys, np.cumsum([0] + self.sizes[:-1]).tolist()))
        self.size = sum(self.sizes)

    def columns(self, key: str, start: int, width: int) -> slice:
        offset = self.offsets[key] + start
        return slice(offset, offset + width)


class _Equations:
    """Robot i's e2 (5)/(28) and coupling (7)/(29) as `Term`s over the
    controller's inputs, named as SyncController's ports."""

    def __init__(self, network: Network, i: int):
        n = self.n = network.n_joints
        self.direct = network.direct
        paper = network.model == DelayModel.PAPER and not self.direct
        incoming = network.incoming(i)
        self.senders = [link.sender for link in incoming]
        self.own_keys = [line.key for line in network.own_history(i)] if paper else []
        own_for_link, own_for_lambda = network.own_history_keys(i) if paper else ([], None)
        self.kp, self.kd = np.diag(network.kp[i]), np.diag(network.kd[i])
        self.lam = np.diag(network.lam[i])
        eye = np.eye(n)
        message, own = (lambda j: neighbor_port_name(j, MESSAGE_PORT)), own_history_port_name
        self.e2_terms: list[Term] = []
        self.coupling_terms: list[Term] = []
        for k_link, link in enumerate(incoming):
            j = link.sender
            beta, k = network.beta[i, j] * eye, network.K[i, j] * eye
            if self.direct:                                              # (5), (7)
                self.e2_terms += [(STATE_PORT, 0, beta), (neighbor_port_name(j, Q_PORT), 0, -beta)]
                self.coupling_terms += [(OWN_E2, 0, k), (neighbor_port_name(j, E2_PORT), 0, -k)]
            elif paper:                                                  # (28), (29)
                own_j = own(own_for_link[k_link])
                self.e2_terms += [(own_j, 0, beta), (message(j), 0, -beta)]
                self.coupling_terms += [(own_j, n, k), (message(j), n, -k)]
            else:                                                        # local (28), (29)
                self.e2_terms += [(STATE_PORT, 0, beta), (message(j), 0, -beta)]
                self.coupling_terms += [(OWN_E2, 0, k), (message(j), n, -k)]
        if paper:
            self.coupling_terms.append((own(own_for_lambda), n, self.lam))  # Λ e2_i(t − τ̄_i)
        else:
            self.coupling_terms.append((OWN_E2, 0, self.lam))                   # Λ e2_i

    def inputs(self) -> _Stack:
        """The exported inputs, named and ordered as SyncController's."""
        n = self.n
        inputs = {STATE_PORT: 2 * n, **{name: n for name in DESIRED_SIGNALS}}
        if self.direct:
            inputs.update({neighbor_port_name(j, Q_PORT): n for j in self.senders})
            inputs.update({neighbor_port_name(j, E2_PORT): n for j in self.senders})
        else:
            inputs.update({neighbor_port_name(j, MESSAGE_PORT): 2 * n for j in self.senders})
            inputs.update({own_history_port_name(key): 2 * n for key in self.own_keys})
        return _Stack(inputs)

    def positions(self) -> _Stack:
        """Direct wiring: the inputs e2 depends on (own state, neighbours' q)."""
        n = self.n
        return _Stack({STATE_PORT: 2 * n, **{neighbor_port_name(j, Q_PORT): n for j in self.senders}})

    def add(self, matrix: np.ndarray, rows, stack: _Stack, terms: list[Term], left: np.ndarray):
        """matrix[rows] += left · Σ terms (over the columns of `stack`)."""
        for key, first, gain in terms:
            if key == OWN_E2:
                self.add(matrix, rows, stack, self.e2_terms, left @ gain)
            else:
                matrix[rows, stack.columns(key, first, self.n)] += left @ gain

    def linear_system(self, U: _Stack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """B, C, D of ż = B u, v̇_des = C z + D u (z = [z1, z2])."""
        n, eye = self.n, np.eye(self.n)
        kp, kd, lam = self.kp, self.kd, self.lam
        q_d, qd_dot, qd_ddot = DESIRED_SIGNALS
        B = np.zeros((2 * n, U.size))                                    # ż1 = q − q_d, ż2 = e2
        B[:n, U.columns(STATE_PORT, 0, n)] = eye
        B[:n, U.columns(q_d, 0, n)] = -eye
        self.add(B, slice(n, 2 * n), U, self.e2_terms, eye)
        # e = (q − q_d) + Λ z1 + z2 (4), (6);  ė = (v − q̇_d) + Λ (q − q_d) + e2;
        # v̇_des = q̈_d − Kp e − Kd ė − Λ (v − q̇_d) + coupling (7), (29).
        C = np.hstack([-kp @ lam, -kp])
        D = np.zeros((n, U.size))
        D[:, U.columns(STATE_PORT, 0, n)] = -kp - kd @ lam               # q
        D[:, U.columns(STATE_PORT, n, n)] = -kd - lam                    # v
        D[:, U.columns(q_d, 0, n)] = kp + kd @ lam
        D[:, U.columns(qd_dot, 0, n)] = kd + lam
        D[:, U.columns(qd_ddot, 0, n)] = eye
        self.add(D, slice(None), U, self.e2_terms, -kd)                  # − Kd e2 of ė
        self.add(D, slice(None), U, self.coupling_terms, eye)
        return B, C, D

    def message_map(self, stack: _Stack) -> np.ndarray:
        """Y with Y u = [e2, q, e2] (e2, then the message [q, e2])."""
        n = self.n
        Y = np.zeros((3 * n, stack.size))
        self.add(Y, slice(0, n), stack, self.e2_terms, np.eye(n))
        Y[n:2 * n, stack.columns(STATE_PORT, 0, n)] = np.eye(n)
        Y[2 * n:] = Y[:n]
        return Y


class CompiledSyncController(Diagram):
    """Controller of robot `robot_index` (0-based) of `network`, made of
    Drake's C++ systems; ports as `SyncController` (see the module doc).

    .. pydrake_system::

        name: robotK.controller
        input_ports:
        - state
        - q_d
        - qd_dot
        - qd_ddot
        - robotJ.q (direct wiring, one per incoming link)
        - robotJ.e2 (direct wiring, one per incoming link)
        - robotJ.message (sampled wiring, one per incoming link)
        - own_history S (sampled wiring, paper model, one per delay length or scheduled line)
        output_ports:
        - q
        - e2
        - message
        - vdot_desired
    """

    def __init__(self, *, network: Network, robot_index: int):
        super().__init__()
        eq = _Equations(network, robot_index)
        n = self._n = eq.n
        self._direct, self._senders, self._own_keys = eq.direct, eq.senders, eq.own_keys
        U = eq.inputs()
        B, C, D = eq.linear_system(U)

        builder = DiagramBuilder()
        targets = {name: [] for name in U.keys}   # subsystem ports of each input
        q_select = builder.AddNamedSystem("q_select", Demultiplexer([n, n]))
        targets[STATE_PORT].append(q_select.get_input_port())
        mux = builder.AddNamedSystem("inputs", Multiplexer(U.sizes))
        for index, key in enumerate(U.keys):
            targets[key].append(mux.get_input_port(index))
        if eq.direct:
            controller, vdot_port, e2_port, message_port = self._add_direct(builder, eq, B, C, D, targets)
        else:
            controller, vdot_port, e2_port, message_port = self._add_sampled(builder, eq, U, B, C, D)
        builder.Connect(mux.get_output_port(0), controller.get_input_port())
        for name, ports in targets.items():
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)
        builder.ExportOutput(q_select.get_output_port(0), Q_PORT)
        builder.ExportOutput(e2_port, E2_PORT)
        builder.ExportOutput(message_port, MESSAGE_PORT)
        builder.ExportOutput(vdot_port, VDOT_DESIRED_PORT)
        builder.BuildInto(self)

    @staticmethod
    def _add_direct(builder, eq: _Equations, B, C, D, targets):
        """τ = 0: the LinearSystem (output v̇_des), and e2 on its own path
        from positions; returns (LinearSystem, v̇_des, e2 and message ports)."""
        n = eq.n
        controller = builder.AddNamedSystem(
            "controller", LinearSystem(np.zeros((2 * n, 2 * n)), B, C, D))
        P = eq.positions()
        positions = builder.AddNamedSystem("positions", Multiplexer(P.sizes))
        for index, key in enumerate(P.keys):
            targets[key].append(positions.get_input_port(index))
        e2_gain = builder.AddNamedSystem("e2_gain", LinearSystem(
            np.zeros((0, 0)), np.zeros((0, P.size)), np.zeros((3 * n, 0)), eq.message_map(P)))
        e2_outputs = builder.AddNamedSystem("e2_outputs", Demultiplexer([n, 2 * n]))
        builder.Connect(positions.get_output_port(0), e2_gain.get_input_port())
        builder.Connect(e2_gain.get_output_port(), e2_outputs.get_input_port())
        return (controller, controller.get_output_port(), e2_outputs.get_output_port(0),
                e2_outputs.get_output_port(1))

    @staticmethod
    def _add_sampled(builder, eq: _Equations, U: _Stack, B, C, D):
        """τ > 0: one LinearSystem of outputs [v̇_des, e2, q, e2], split;
        returns (LinearSystem, v̇_des, e2 and message ports)."""
        n = eq.n
        controller = builder.AddNamedSystem("controller", LinearSystem(
            np.zeros((2 * n, 2 * n)), B, np.vstack([C, np.zeros((3 * n, 2 * n))]),
            np.vstack([D, eq.message_map(U)])))
        outputs = builder.AddNamedSystem("outputs", Demultiplexer([n, n, 2 * n]))
        builder.Connect(controller.get_output_port(), outputs.get_input_port())
        return controller, *(outputs.get_output_port(k) for k in range(3))

    # Port accessors (as SyncController's).
    def get_state_input_port(self):
        return self.GetInputPort(STATE_PORT)

    def get_desired_input_ports(self):
        """(q_d, qd_dot, qd_ddot) input ports."""
        return tuple(self.GetInputPort(name) for name in DESIRED_SIGNALS)

    def get_neighbor_input_ports(self, k: int):
        """The k-th incoming link's ports: (q, e2) when wired directly, else
        (message,)."""
        j = self._senders[k]
        if self._direct:
            return (self.GetInputPort(neighbor_port_name(j, Q_PORT)),
                    self.GetInputPort(neighbor_port_name(j, E2_PORT)))
        return (self.GetInputPort(neighbor_port_name(j, MESSAGE_PORT)),)

    def get_own_history_input_port(self, key: int | str):
        """The own-history line `key` (`OwnHistory.key`)."""
        if key not in self._own_keys:
            raise KeyError(key)
        return self.GetInputPort(own_history_port_name(key))

    def get_q_output_port(self):
        return self.GetOutputPort(Q_PORT)

    def get_e2_output_port(self):
        return self.GetOutputPort(E2_PORT)

    def get_message_output_port(self):
        return self.GetOutputPort(MESSAGE_PORT)

    def get_vdot_desired_output_port(self):
        return self.GetOutputPort(VDOT_DESIRED_PORT)
