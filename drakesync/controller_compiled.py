"""The synchronisation controller of one robot from Drake's C++ systems.

`CompiledSyncController` computes what `drakesync.controller.SyncController`
computes, eqs. (4)-(7) and (28)-(29), with the same ports, but it is a
`Diagram` of Drake primitives, so no Python runs while it is simulated.  The
controller is linear in its inputs: with the integral states z = [z1, z2]

    ż   = B u                    ż1 = q − q_d, ż2 = e2              (4)-(6)
    v̇_des = C z + D u                                               (7)

where u stacks the robot's state, the desired trajectory, its own e2 and the
coupling inputs.  Only the robot's own links enter its matrices (sparse
coupling: each matrix is a few n×n blocks per incoming link, never N wide).

Inside (n joints; m incoming links; "robotJ" each neighbour, ascending):

    state ──┬──────────────────────────▶ [q_gain] ────────────────▶ q
            │   neighbour positions     ┌─────────────┐
            ├─▶ [positions mux] ───────▶│ e2_gain     ├──┬────────▶ e2
            │    (direct: robotJ.q;     │ message_gain├──┼────────▶ message
            │     sampled: robotJ.message, own_history S)│
            │                           └─────────────┘  │
            │   q_d, qd_dot, qd_ddot, e2, coupling inputs│
            └─▶ [inputs mux] ◀───────────────────────────┘
                      │      (direct: robotJ.e2; sampled: messages, own_history)
                      ▼
                [integrals]  LinearSystem, state z1, z2 ──────────▶ vdot_desired

`q` depends on `state` only, and `e2`/`message` depend on positions, never on
a neighbour's e2 (the `robotJ.e2` inputs reach only the integrals system,
whose output `vdot_desired` feeds inverse dynamics): with τ = 0 the direct
wiring has no algebraic loop, as with the Python controller.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LinearSystem, MatrixGain, Multiplexer

from drakesync.network import Network, robot_name


class _Stack:
    """Column layout of a stacked input vector: named blocks of columns."""

    def __init__(self):
        self.sizes: list[int] = []
        self.offsets: dict[str, int] = {}
        self.size = 0

    def add(self, key: str, size: int) -> None:
        self.offsets[key] = self.size
        self.sizes.append(size)
        self.size += size

    def columns(self, key: str, start: int, width: int) -> slice:
        offset = self.offsets[key] + start
        return slice(offset, offset + width)


class CompiledSyncController(Diagram):
    """Controller of robot `robot_index` (0-based) of `network`, made of
    Drake's C++ systems; ports as `SyncController` (see the module doc)."""

    def __init__(self, *, network: Network, robot_index: int):
        super().__init__()
        i = robot_index
        n = self._n = network.n_joints
        self._direct = network.direct
        paper = network.model == "paper"
        incoming = network.incoming(i)
        senders = [robot_name(link.sender) for link in incoming]
        beta = [network.beta[i, link.sender] for link in incoming]
        K = [network.K[i, link.sender] for link in incoming]
        kp, kd = np.diag(network.kp[i]), np.diag(network.kd[i])
        lam = np.diag(network.lam[i])
        eye = np.eye(n)
        own_steps = network.own_history_steps(i) if (not self._direct and paper) else []

        # The exported inputs, in SyncController's order: name -> size.
        inputs = {"state": 2 * n, "q_d": n, "qd_dot": n, "qd_ddot": n}
        if self._direct:
            inputs.update({f"{s}.q": n for s in senders})
            inputs.update({f"{s}.e2": n for s in senders})
        else:
            inputs.update({f"{s}.message": 2 * n for s in senders})
            inputs.update({f"own_history {s}": 2 * n for s in own_steps})

        # Positions stack P: what e2 (5)/(28) is made of.
        P = _Stack()
        P.add("state", 2 * n)
        if self._direct:
            for s in senders:
                P.add(f"{s}.q", n)
        else:
            for s in senders:
                P.add(f"{s}.message", 2 * n)
            for s in own_steps:
                P.add(f"own_history {s}", 2 * n)
        e2_of_P = np.zeros((n, P.size))
        for link, s, b in zip(incoming, senders, beta):
            if self._direct:                                   # (5)
                e2_of_P[:, P.columns("state", 0, n)] += b * eye
                e2_of_P[:, P.columns(f"{s}.q", 0, n)] -= b * eye
            elif paper:                                        # (28)
                e2_of_P[:, P.columns(f"own_history {link.steps}", 0, n)] += b * eye
                e2_of_P[:, P.columns(f"{s}.message", 0, n)] -= b * eye
            else:                                              # local (28)
                e2_of_P[:, P.columns("state", 0, n)] += b * eye
                e2_of_P[:, P.columns(f"{s}.message", 0, n)] -= b * eye
        q_of_P = np.zeros((n, P.size))
        q_of_P[:, P.columns("state", 0, n)] = eye
        message_of_P = np.vstack([q_of_P, e2_of_P])

        # Inputs stack U of the integrals system.
        U = _Stack()
        for key in ("state", "q_d", "qd_dot", "qd_ddot"):
            U.add(key, inputs[key])
        U.add("e2", n)
        if self._direct:
            for s in senders:
                U.add(f"{s}.e2", n)
        elif paper:
            for s in senders:
                U.add(f"{s}.message", 2 * n)
            for s in own_steps:
                U.add(f"own_history {s}", 2 * n)
        else:
            for s in senders:
                U.add(f"{s}.message", 2 * n)

        def block(matrix, key, start=0):
            return matrix[:, U.columns(key, start, n)]

        # ż1 = q − q_d, ż2 = e2.
        B = np.zeros((2 * n, U.size))
        B[:n, U.columns("state", 0, n)] = eye
        B[:n, U.columns("q_d", 0, n)] = -eye
        B[n:, U.columns("e2", 0, n)] = eye
        # e = (q − q_d) + Λ z1 + z2 (4), (6);  ė = (v − q̇_d) + Λ (q − q_d) + e2;
        # v̇_des = q̈_d − Kp e − Kd ė − Λ (v − q̇_d) + coupling (7).
        C = np.hstack([-kp @ lam, -kp])
        D = np.zeros((n, U.size))
        D[:, U.columns("state", 0, n)] = -kp - kd @ lam                    # q
        D[:, U.columns("state", n, n)] = -kd - lam                         # v
        D[:, U.columns("q_d", 0, n)] = kp + kd @ lam
        D[:, U.columns("qd_dot", 0, n)] = kd + lam
        D[:, U.columns("qd_ddot", 0, n)] = eye
        D[:, U.columns("e2", 0, n)] = -kd
        # coupling: Σ_j K_ij (e2_i − e2_j) + Λ e2_i, each model's delays (7)/(29).
        for link, s, k in zip(incoming, senders, K):
            if self._direct:                                               # (7)
                D[:, U.columns("e2", 0, n)] += k * eye
                D[:, U.columns(f"{s}.e2", 0, n)] -= k * eye
            elif paper:                                                    # (29)
                D[:, U.columns(f"own_history {link.steps}", n, n)] += k * eye
                D[:, U.columns(f"{s}.message", n, n)] -= k * eye
            else:                                                          # local (29)
                D[:, U.columns("e2", 0, n)] += k * eye
                D[:, U.columns(f"{s}.message", n, n)] -= k * eye
        if paper and not self._direct:
            D[:, U.columns(f"own_history {own_steps[-1]}", n, n)] += lam   # Λ e2_i(t − τ̄_i)
        else:
            D[:, U.columns("e2", 0, n)] += lam

        builder = DiagramBuilder()
        q_gain = builder.AddNamedSystem("q_gain", MatrixGain(np.hstack([eye, np.zeros((n, n))])))
        positions = builder.AddNamedSystem("positions", Multiplexer(P.sizes))
        e2_gain = builder.AddNamedSystem("e2_gain", MatrixGain(e2_of_P))
        message_gain = builder.AddNamedSystem("message_gain", MatrixGain(message_of_P))
        stacked = builder.AddNamedSystem("inputs", Multiplexer(U.sizes))
        integrals = builder.AddNamedSystem(
            "integrals", LinearSystem(np.zeros((2 * n, 2 * n)), B, C, D))
        builder.Connect(positions.get_output_port(0), e2_gain.get_input_port())
        builder.Connect(positions.get_output_port(0), message_gain.get_input_port())
        builder.Connect(stacked.get_output_port(0), integrals.get_input_port())

        # Where each exported input goes: (multiplexer, its stack) pairs.
        targets = {name: [] for name in inputs}
        targets["state"].append(q_gain.get_input_port())
        for mux, stack in ((positions, P), (stacked, U)):
            for index, key in enumerate(stack.offsets):
                if key in targets:
                    targets[key].append(mux.get_input_port(index))
                else:  # e2, computed here
                    builder.Connect(e2_gain.get_output_port(), mux.get_input_port(index))
        for name, ports in targets.items():
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)
        builder.ExportOutput(q_gain.get_output_port(), "q")
        builder.ExportOutput(e2_gain.get_output_port(), "e2")
        builder.ExportOutput(message_gain.get_output_port(), "message")
        builder.ExportOutput(integrals.get_output_port(), "vdot_desired")
        builder.BuildInto(self)

        self._senders = senders
        self._own_steps = own_steps

    # Port accessors (as SyncController's).
    def get_state_input_port(self):
        return self.GetInputPort("state")

    def get_desired_input_ports(self):
        """(q_d, qd_dot, qd_ddot) input ports."""
        return tuple(self.GetInputPort(name) for name in ("q_d", "qd_dot", "qd_ddot"))

    def get_neighbor_input_ports(self, k: int):
        """The k-th incoming link's ports: (q, e2) when wired directly, else
        (message,)."""
        s = self._senders[k]
        if self._direct:
            return self.GetInputPort(f"{s}.q"), self.GetInputPort(f"{s}.e2")
        return (self.GetInputPort(f"{s}.message"),)

    def get_own_history_input_port(self, steps: int):
        if steps not in self._own_steps:
            raise KeyError(steps)
        return self.GetInputPort(f"own_history {steps}")

    def get_q_output_port(self):
        return self.GetOutputPort("q")

    def get_e2_output_port(self):
        return self.GetOutputPort("e2")

    def get_message_output_port(self):
        return self.GetOutputPort("message")

    def get_vdot_desired_output_port(self):
        return self.GetOutputPort("vdot_desired")
