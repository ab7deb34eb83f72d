"""Many runs with a question: campaigns (split along their jobs: points, records, spec, store,
pool, and the orchestration in campaign), their summary, the robustness margin, the conditions
table, the benchmark, the cruise point.

May import: core, compiled, sim, derive's tables (bench: the symbolic side, lazily). Nothing of
report, fmu or cli.
"""
