"""The oracle: optimal control on the scenario's true plant over a window, a lower bound on what
any controller can do there (docs/oracle.md): the NLP (problem, its compiled interval
derivatives in compiled), its solve and check (solve), its answer as files (result), the
checked request (request), the recovery window the studies ask for (recovery) and whether
it can be flown at all (feasible: the flyable ceiling's question, proved by replay).

May import: core, compiled, sim, derive's tables (the symbolic side lazily, where the NLP is
made). Nothing of studies, report, fmu or cli (the studies and the command line import it).
"""
