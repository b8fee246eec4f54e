"""Analysis of recorded runs (numpy, scipy, matplotlib; no rclpy).

- ``metrics``: metrics of a run on plain arrays, ``summarise_run`` and the streaming path;
- ``figures``: PNG figures matching the paper's figures;
- ``claims``: the paper's quantitative claims and their checks;
- ``report``: results/report.md and results/metrics.json.
"""
