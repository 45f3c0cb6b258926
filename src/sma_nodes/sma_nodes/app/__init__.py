"""The workflows a command runs (run, optimise, study, robust tuning, comparison, identify,
excite, bench) and their reports and plots."""

