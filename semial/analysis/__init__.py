"""Reading finished runs: the report over run folders (:mod:`~semial.analysis.report`), the
pre-registered findings and their verdicts (:mod:`~semial.analysis.findings`), paired
intervals and power (:mod:`~semial.analysis.power`), and what the images saw of the world
(:mod:`~semial.analysis.seen`). Nothing here changes a run."""
