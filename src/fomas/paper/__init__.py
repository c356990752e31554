"""The paper's own room: its claims judged as measured, and table 1's baselines.

:mod:`fomas.paper.claims` checks the abstract's, section 5's, table 2's and table 1's
claims on a run's metrics; :mod:`fomas.paper.baselines` builds table 1's rows (no fault
tolerance, fault tolerance only, + saturation handling, the proposed scheme) as
overrides of a scenario.
"""
