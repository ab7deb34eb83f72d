"""Tuning a controller's runtime keys by CMA-ES over a declared campaign (the command: `ahv
tune`): the search space (space), the objective and its runs (objective), the run scores and
their aggregate (score), the resumable search (search) and its files (files, plot).

May import: core, compiled, sim, studies (the campaign's runs and pool, the conditions table)
and derive's tables. Nothing of report, fmu or cli (the command line imports it).
"""
