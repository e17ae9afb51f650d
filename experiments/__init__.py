"""comap.experiments: the paper's experiments on the fleet simulator (``comap-sim``).

Pre-planning with the GA (``gcs.preplan``) then flying the plan in the in-process simulator
(``sitl_mock.fleetsim``): :mod:`experiments.runs` (``preplan``, ``simulate``), the ``comap-sim`` CLI
(:mod:`experiments.sim_cli`), Table 1 (:mod:`experiments.sim_table1`), safe flight
(:mod:`experiments.sim_safety`), the reach study (:mod:`experiments.reach`) and the run pictures
(:mod:`experiments.plots`). The simulator itself never imports the pre-planner.
"""
