"""The synchronisation controller of one robot, eqs. (4)-(7) and (28)-(29).

`SyncController` computes the desired joint acceleration v̇_des of (7); the
torque τ_i = M_i v̇_des + C_i q̇_i + g_i (7) is the controller model's inverse
dynamics (Drake's `InverseDynamics`, wired beside it by the Diagram).

Ports (n joints; "robotJ" for each neighbour j, ascending):

                            ┌─────────────────────┐
    state (2n: q, v) ──────▶│                     ├──▶ q            (n, rad)
    q_d, qd_dot, qd_ddot ──▶│                     ├──▶ e2           (n, rad)
    direct wiring (τ = 0):  │  robotK.controller  ├──▶ message      (2n: q, e2)
      robotJ.q, robotJ.e2 ─▶│                     ├──▶ vdot_desired (n, rad/s²)
    sampled wiring:         │  continuous state   │
      robotJ.message ──────▶│  z1, z2 (n each)    │
      own_history S ───────▶│  (`paper` only)     │
                            └─────────────────────┘

Direct wiring carries a neighbour's q and e2 on separate ports so that the
declared dependencies break the τ = 0 loop (q needs the robot's own state
only, e2 needs positions, never another robot's e2).  Sampled wiring carries
the delayed message [q_j, e2_j] of each link; under the `paper` model the
robot's own message passes through one `own_history S` line for each delay
length S (periods) of its incoming links (28)-(29), and where a link follows
an arrival schedule, through an `own_history robotJ` line as old as the
message held from robot J and an `own_history oldest` line for the Λ_i e2_i
term (`Network.own_history`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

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


class SyncController(LeafSystem):
    """Controller of robot `robot_index` (0-based) of `network`.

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
        i = robot_index
        n = self._n = network.n_joints
        self._direct = network.direct
        self._paper = network.model == DelayModel.PAPER
        self._kp, self._kd, self._lam = network.kp[i], network.kd[i], network.lam[i]
        incoming = network.incoming(i)
        self._beta = np.array([network.beta[i, link.sender] for link in incoming])
        self._K = np.array([network.K[i, link.sender] for link in incoming])

        self._state_port = self.DeclareVectorInputPort(STATE_PORT, 2 * n)
        self._desired_ports = tuple(self.DeclareVectorInputPort(name, n) for name in DESIRED_SIGNALS)
        position_inputs = [self._state_port]
        if self._direct:
            self._neighbor_q_ports = [
                self.DeclareVectorInputPort(neighbor_port_name(link.sender, Q_PORT), n)
                for link in incoming]
            self._neighbor_e2_ports = [
                self.DeclareVectorInputPort(neighbor_port_name(link.sender, E2_PORT), n)
                for link in incoming]
            position_inputs += self._neighbor_q_ports
        else:
            self._message_ports = [
                self.DeclareVectorInputPort(neighbor_port_name(link.sender, MESSAGE_PORT), 2 * n)
                for link in incoming]
            position_inputs += self._message_ports
            if self._paper:
                self._own_history_ports = {
                    line.key: self.DeclareVectorInputPort(own_history_port_name(line.key), 2 * n)
                    for line in network.own_history(i)}
                # For each neighbour, the own-history line like-aged with it; and τ̄_i's.
                per_link, for_lambda = network.own_history_keys(i)
                self._own_for_link = [self._own_history_ports[key] for key in per_link]
                self._own_for_max = self._own_history_ports[for_lambda]
                position_inputs += list(self._own_history_ports.values())

        self.DeclareContinuousState(2 * n)  # z1, z2
        self._q_port = self.DeclareVectorOutputPort(
            Q_PORT, n, self._calc_q,
            prerequisites_of_calc={self._state_port.ticket()})
        e2_prerequisites = {port.ticket() for port in position_inputs}
        self._e2_port = self.DeclareVectorOutputPort(
            E2_PORT, n, self._calc_e2_output, prerequisites_of_calc=e2_prerequisites)
        self._message_port = self.DeclareVectorOutputPort(
            MESSAGE_PORT, 2 * n, self._calc_message, prerequisites_of_calc=e2_prerequisites)
        self._vdot_port = self.DeclareVectorOutputPort(VDOT_DESIRED_PORT, n, self._calc_vdot)

    # Port accessors.
    def get_state_input_port(self):
        return self._state_port

    def get_desired_input_ports(self):
        """(q_d, qd_dot, qd_ddot) input ports."""
        return self._desired_ports

    def get_neighbor_input_ports(self, k: int):
        """The k-th incoming link's ports: (q, e2) when wired directly, else
        (message,)."""
        if self._direct:
            return self._neighbor_q_ports[k], self._neighbor_e2_ports[k]
        return (self._message_ports[k],)

    def get_own_history_input_port(self, key: int | str):
        """The own-history line `key` (`OwnHistory.key`: steps S, `robotJ`
        or `oldest`)."""
        return self._own_history_ports[key]

    def get_q_output_port(self):
        return self._q_port

    def get_e2_output_port(self):
        return self._e2_port

    def get_message_output_port(self):
        return self._message_port

    def get_vdot_desired_output_port(self):
        return self._vdot_port

    # Calculations.
    def _q(self, context) -> np.ndarray:
        return self._state_port.Eval(context)[: self._n]

    def _calc_q(self, context, output: BasicVector):
        output.SetFromVector(self._q(context))

    def _calc_e2(self, context) -> np.ndarray:
        n = self._n
        q = self._q(context)
        e2 = np.zeros(n)
        if self._direct:
            for beta, port in zip(self._beta, self._neighbor_q_ports):
                e2 += beta * (q - port.Eval(context))                    # (5)
        elif self._paper:
            for beta, port, own in zip(self._beta, self._message_ports, self._own_for_link):
                e2 += beta * (own.Eval(context)[:n] - port.Eval(context)[:n])  # (28)
        else:
            for beta, port in zip(self._beta, self._message_ports):
                e2 += beta * (q - port.Eval(context)[:n])               # local (28)
        return e2

    def _calc_e2_output(self, context, output: BasicVector):
        output.SetFromVector(self._calc_e2(context))

    def _calc_message(self, context, output: BasicVector):
        output.SetFromVector(np.concatenate([self._q(context), self._e2_port.Eval(context)]))

    def _coupling(self, context, e2: np.ndarray) -> np.ndarray:
        """Σ_j K_ij (e2_i − e2_j) + Λ_i e2_i with each model's delays (7)/(29)."""
        n = self._n
        c = np.zeros(n)
        if self._direct:
            for k, port in zip(self._K, self._neighbor_e2_ports):
                c += k * (e2 - port.Eval(context))                       # (7)
            return c + self._lam * e2
        if self._paper:
            for k, port, own in zip(self._K, self._message_ports, self._own_for_link):
                c += k * (own.Eval(context)[n:] - port.Eval(context)[n:])  # (29)
            return c + self._lam * self._own_for_max.Eval(context)[n:]
        for k, port in zip(self._K, self._message_ports):
            c += k * (e2 - port.Eval(context)[n:])                       # local (29)
        return c + self._lam * e2

    def _calc_vdot(self, context, output: BasicVector):
        n = self._n
        x = self._state_port.Eval(context)
        q, v = x[:n], x[n:]
        z = context.get_continuous_state_vector().CopyToVector()
        z1, z2 = z[:n], z[n:]
        q_d, qd_dot, qd_ddot = (port.Eval(context) for port in self._desired_ports)
        e2 = self._e2_port.Eval(context)
        lam = self._lam
        e1 = (q - q_d) + lam * z1                                         # (4)
        e = e1 + z2                                                       # (6)
        e_dot = (v - qd_dot) + lam * (q - q_d) + e2
        vdot = (qd_ddot - self._kp * e - self._kd * e_dot - lam * (v - qd_dot)
                + self._coupling(context, e2))                           # (7)
        output.SetFromVector(vdot)

    def DoCalcTimeDerivatives(self, context, derivatives):
        q = self._q(context)
        q_d = self._desired_ports[0].Eval(context)
        e2 = self._e2_port.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([q - q_d, e2]))  # ż1, ż2
