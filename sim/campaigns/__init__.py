"""The campaigns: many runs and their verdicts. The evaluation (``evaluate``, its command and
its ``report``), the fault campaign (``fault_campaign``) and the soak (``soak``), each on the
runners below them (in-process, SITL) and the single run's summary and plots."""
