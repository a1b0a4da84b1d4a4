"""The ARCH-COMP AINNCS benchmarks through SYSTEM.json: `sdcp arch` (docs/architecture.md).

suite.py      the suite manifest (instances: SYSTEM.json, initial set, horizon) and the networks folder
published.py  the published ARCH-COMP times of the other tools (published.json, with its source)
falsify.py    falsification by simulation: a run that breaks the property is a witness
reach.py      the engine's analysis with bisection of the initial set where a first try is unknown
check.py      soundness: simulated runs inside the flowpipe boxes at every integration sub-step
figure.py     a PNG per instance: flowpipe boxes, runs and the specification's sets
perception.py the perception settings (--perception): a perceived state under state-dependent noise, bounds calibrated and verified
commands.py   the `sdcp arch` command: table.md, summary.json, witnesses, figures
"""
