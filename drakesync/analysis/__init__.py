"""Stability analysis of the delayed synchronisation controller (issue 4).

`linear_model` turns a scenario's closed loop into linear delay systems per
joint, `spectral` computes their characteristic roots and exact delay
margin, `lmi` the delay-dependent LMIs (the paper's (41) and a sound
Jensen LMI), `report.analyze` puts everything together for the CLI's
`analyze` command and `plots` draws it.
"""
