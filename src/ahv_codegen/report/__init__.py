"""The paper's figures and Table 5 as a report: data (the runs, cached), figures (one spec per
figure, plotted and captioned from the data and its scenario), writer (PNG, PDF, report.md).
Another scenario's Figures 1-4: responses (their rows, from the model's definition),
scenario_figures and scenario_captions. `python -m ahv_codegen.report` is `ahv report`
(__main__).

May import: core, compiled, sim, derive's tables. Nothing of studies, fmu or cli.
"""
