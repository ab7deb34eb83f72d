"""FMI export: the AHV plant (and later the controller) as FMUs that FMI tools validate and run.

variables/units/plant describe what an FMU exposes, templates/fmu/ render it, binary/archive
build and write it, cli is the command (`python -m ahv_codegen.fmu --out DIR`).
"""
