"""One closed-loop run and its outputs: simulate (the compiled rollout in slices), batch (many
runs per call), reference_loop (the numpy reference), trim, outputs (files and console numbers).
`python -m ahv_codegen.sim` is `ahv sim` (__main__).

May import: core, compiled, derive's tables. Nothing of studies, report, fmu or cli.
"""
