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

from drakesync.network import Network, robot_name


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


class CompiledSyncController(Diagram):
    """Controller of robot `robot_index` (0-based) of `network`, made of
    Drake's C++ systems; ports as `SyncController` (see the module doc)."""

    def __init__(self, *, network: Network, robot_index: int):
        super().__init__()
        i = robot_index
        n = self._n = network.n_joints
        direct = self._direct = network.direct
        paper = network.model == "paper" and not direct
        incoming = network.incoming(i)
        senders = self._senders = [robot_name(link.sender) for link in incoming]
        own_steps = self._own_steps = network.own_history_steps(i) if paper else []
        kp, kd = np.diag(network.kp[i]), np.diag(network.kd[i])
        lam = np.diag(network.lam[i])
        eye = np.eye(n)

        # The exported inputs, named and ordered as SyncController's.
        inputs = {"state": 2 * n, "q_d": n, "qd_dot": n, "qd_ddot": n}
        if direct:
            inputs.update({f"{s}.q": n for s in senders})
            inputs.update({f"{s}.e2": n for s in senders})
        else:
            inputs.update({f"{s}.message": 2 * n for s in senders})
            inputs.update({f"own_history {s}": 2 * n for s in own_steps})
        U = _Stack(inputs)

        # e2 and the coupling as terms (input, first element, n×n gain):
        # e2 = Σ gain · u[input][first : first + n]; the input "e2" stands
        # for the robot's own e2 (its terms).
        own = "own_history {}".format
        e2_terms, coupling_terms = [], []
        for link, s in zip(incoming, senders):
            beta, k = network.beta[i, link.sender] * eye, network.K[i, link.sender] * eye
            if direct:                                                   # (5), (7)
                e2_terms += [("state", 0, beta), (f"{s}.q", 0, -beta)]
                coupling_terms += [("e2", 0, k), (f"{s}.e2", 0, -k)]
            elif paper:                                                  # (28), (29)
                e2_terms += [(own(link.steps), 0, beta), (f"{s}.message", 0, -beta)]
                coupling_terms += [(own(link.steps), n, k), (f"{s}.message", n, -k)]
            else:                                                        # local (28), (29)
                e2_terms += [("state", 0, beta), (f"{s}.message", 0, -beta)]
                coupling_terms += [("e2", 0, k), (f"{s}.message", n, -k)]
        if paper:
            coupling_terms.append((own(own_steps[-1]), n, lam))         # Λ e2_i(t − τ̄_i)
        else:
            coupling_terms.append(("e2", 0, lam))                        # Λ e2_i

        def add(matrix, rows, stack, terms, left):
            """matrix[rows] += left · Σ terms (over the columns of `stack`)."""
            for key, first, gain in terms:
                if key == "e2":
                    add(matrix, rows, stack, e2_terms, left @ gain)
                else:
                    matrix[rows, stack.columns(key, first, n)] += left @ gain

        # ż1 = q − q_d, ż2 = e2.
        B = np.zeros((2 * n, U.size))
        B[:n, U.columns("state", 0, n)] = eye
        B[:n, U.columns("q_d", 0, n)] = -eye
        add(B, slice(n, 2 * n), U, e2_terms, eye)
        # e = (q − q_d) + Λ z1 + z2 (4), (6);  ė = (v − q̇_d) + Λ (q − q_d) + e2;
        # v̇_des = q̈_d − Kp e − Kd ė − Λ (v − q̇_d) + coupling (7), (29).
        C = np.hstack([-kp @ lam, -kp])
        D = np.zeros((n, U.size))
        D[:, U.columns("state", 0, n)] = -kp - kd @ lam                  # q
        D[:, U.columns("state", n, n)] = -kd - lam                       # v
        D[:, U.columns("q_d", 0, n)] = kp + kd @ lam
        D[:, U.columns("qd_dot", 0, n)] = kd + lam
        D[:, U.columns("qd_ddot", 0, n)] = eye
        add(D, slice(None), U, e2_terms, -kd)                            # − Kd e2 of ė
        add(D, slice(None), U, coupling_terms, eye)

        builder = DiagramBuilder()
        targets = {name: [] for name in inputs}   # subsystem ports of each input
        q_select = builder.AddNamedSystem("q_select", Demultiplexer([n, n]))
        targets["state"].append(q_select.get_input_port())
        mux = builder.AddNamedSystem("inputs", Multiplexer(U.sizes))
        for index, key in enumerate(U.keys):
            targets[key].append(mux.get_input_port(index))
        zero = np.zeros((2 * n, 2 * n))
        if direct:
            controller = builder.AddNamedSystem("controller", LinearSystem(zero, B, C, D))
            P = _Stack({"state": 2 * n, **{f"{s}.q": n for s in senders}})
            positions = builder.AddNamedSystem("positions", Multiplexer(P.sizes))
            for index, key in enumerate(P.keys):
                targets[key].append(positions.get_input_port(index))
            Y = np.zeros((3 * n, P.size))                                # [e2, q, e2]
            add(Y, slice(0, n), P, e2_terms, eye)
            Y[n:2 * n, P.columns("state", 0, n)] = eye
            Y[2 * n:] = Y[:n]
            e2_gain = builder.AddNamedSystem("e2_gain", LinearSystem(
                np.zeros((0, 0)), np.zeros((0, P.size)), np.zeros((3 * n, 0)), Y))
            e2_outputs = builder.AddNamedSystem("e2_outputs", Demultiplexer([n, 2 * n]))
            builder.Connect(positions.get_output_port(0), e2_gain.get_input_port())
            builder.Connect(e2_gain.get_output_port(), e2_outputs.get_input_port())
            vdot_port = controller.get_output_port()
            e2_port, message_port = e2_outputs.get_output_port(0), e2_outputs.get_output_port(1)
        else:
            Y = np.zeros((3 * n, U.size))                                # [e2, q, e2]
            add(Y, slice(0, n), U, e2_terms, eye)
            Y[n:2 * n, U.columns("state", 0, n)] = eye
            Y[2 * n:] = Y[:n]
            controller = builder.AddNamedSystem("controller", LinearSystem(
                zero, B, np.vstack([C, np.zeros((3 * n, 2 * n))]), np.vstack([D, Y])))
            outputs = builder.AddNamedSystem("outputs", Demultiplexer([n, n, 2 * n]))
            builder.Connect(controller.get_output_port(), outputs.get_input_port())
            vdot_port, e2_port, message_port = (outputs.get_output_port(k) for k in range(3))
        builder.Connect(mux.get_output_port(0), controller.get_input_port())
        for name, ports in targets.items():
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)
        builder.ExportOutput(q_select.get_output_port(0), "q")
        builder.ExportOutput(e2_port, "e2")
        builder.ExportOutput(message_port, "message")
        builder.ExportOutput(vdot_port, "vdot_desired")
        builder.BuildInto(self)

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
