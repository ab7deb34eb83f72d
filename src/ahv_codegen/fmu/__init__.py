"""FMI export: the plant, the controller and the closed loop as FMUs (FMI 2 or 3), and an SSP.

What each FMU exposes: variables/units (data), plant/controller/closed_loop (from the model's
tables, the loop layouts and the generated headers' ports/parameters). How it is made:
templates/fmu/ rendered by render, package (GUID, binary via binary and headers), archive
(deterministic zips, renamed into place), ssp (the coupled system). cli is the command,
`python -m ahv_codegen.fmu --out DIR` (docs/fmi.md).
"""
