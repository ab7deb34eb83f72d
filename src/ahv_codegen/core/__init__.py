"""Pure data and rules, no compiled code: the errors and their exit codes, where the data folders
are, atomic writes, the scenario (its schema, reading TOML once), the controllers' registry, the
paper's design rules, the sensor noise's definition.

May import: derive's tables (models, model_def, loop_layout: plain Python, no CasADi). Nothing
of compiled, sim, studies, report, fmu or cli.
"""
