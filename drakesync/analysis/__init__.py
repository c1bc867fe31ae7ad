"""Stability analysis of the delayed synchronisation controller (issues 4,
16, 21).

`linear_model` turns a scenario's closed loop into linear delay systems per
joint, `spectral` computes their characteristic roots, `margins` the exact
delay margin of the continuous-delay model (and the file caches of the
sweep pictures), `sampled` the exact margin of the sampled loop the engines
run, `lmi` the delay-dependent LMIs (the paper's (41), a sound Jensen LMI,
the interval LMI), `varying` the certificates for varying message ages
(jitter, lost runs), `jump` mean-square stability under random loss and
the period map of periodic age schedules, `report.analyze` puts everything
together for the CLI's `analyze` command and `plots` draws it.
"""
