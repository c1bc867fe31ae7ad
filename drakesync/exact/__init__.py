"""The exact sampled-data engine: `EXACT.run(plan) -> Result`.

Modules: `engine` (the period updates and the run), `kernel` (the Numba
update loop), `torque` (NumPy code for τ from Drake's symbolic arm).

With the controller's model equal to the arm (no model error, no external
torque) inverse dynamics cancels the arm: q̈_i = v̇_des_i (7).  Each joint of
each robot is then a linear time-invariant system in the error coordinates

    s = (x, ẋ, z1, z2),   x = q_i − q_d,   ẋ = q̇_i − q̇_d,

driven by what the network delivers.  Between two communication instants
t_k = k h and t_{k+1} every delayed quantity is a held sample, so one period
is the exact update

    s_{k+1} = Φ s_k + Φ_y y_k + Γ u_k

with Φ, Φ_y, Γ from one matrix exponential per (robot, joint) block, computed
once.  y = (sin(ω t + φ), cos(ω t + φ)) is the sine trajectory's oscillator
(evaluated in closed form at t_k), u = (u_e, u_c) the held inputs:

    e2_i(t)   = b_i x_i(t) + b_i A y1(t) + u_e             (5)/(28)
    coupling  = g_i e2_i(t) + u_c                           (7)/(29)

- `paper` model (28)-(29): b = g = 0, every term is a delayed sample;
  u_e = Σ_j β_ij [q_i − q_j](t_{k−S_ij}) and
  u_c = Σ_j K_ij [e2_i − e2_j](t_{k−S_ij}) + Λ_i e2_i(t_{k−S̄_i});
  q_d cancels exactly, so y does not enter (Φ_y = 0).
- `local` model: b_i = Σ_j β_ij, g_i = Σ_j K_ij + Λ_i (the robot's own
  current signals), u_e = b_i offset − Σ_j β_ij q_j(t_{k−S_ij}),
  u_c = −Σ_j K_ij e2_j(t_{k−S_ij}).

Sampling follows docs/specification.md exactly as the Diagram's `DiscreteTimeDelay`s do: the
message m_i sampled at t_k is [q_i(t_k), e2_i(t_k⁻)] (the e2 in force just
before t_k), a link of S periods delivers m(t_{k−S}) on (t_k, t_{k+1}], and
every message before t = 0 is the initial message.  Logged samples are the
values just before each instant's update, as the Diagram's loggers see them.
The update loop is a Numba kernel (a Drake discrete system costs at least one
C++ simulator step, about 2.4 us, per period: above the 1e-4 s per simulated
second target at N = 3), with cost linear in robots plus links.

With τ = 0 on every link nothing is sampled: each joint of the whole network
is one continuous linear system (x, ẋ, z1, z2 of all N robots, 4N states), and
each logging step is one dense matrix exponential; its cost grows as N².

Torques τ_i = M_i(q) q̈ + C_i(q, q̇) q̇ + g_i(q) (7) are evaluated at the
logged samples from Drake's symbolic inverse dynamics of each model file,
compiled once to NumPy code.
"""

from drakesync.exact.engine import EXACT, ExactEngine

__all__ = ["EXACT", "ExactEngine"]
