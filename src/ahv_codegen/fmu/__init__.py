"""FMI export: a model's plant, controller and closed loop as FMUs (FMI 2 or 3), and an SSP.

What each FMU exposes: variables/units (data), plant/controller/closed_loop (from the model's
tables, the loop layouts and the generated headers' ports/parameters; loop_sources: which
emitted loop code of the scenario's model they wrap). How it is made:
templates/fmu/ rendered by render, package (GUID, binary via binary and headers), archive
(deterministic zips, renamed into place), ssp (the coupled system). cli is the command,
`python -m ahv_codegen.fmu --out DIR [--model NAME]` (docs/fmi.md).
"""
