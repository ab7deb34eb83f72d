"""FMI export: a model's plant, controller and closed loop as FMUs (FMI 2 or 3), and an SSP.

What each FMU exposes: variables/units (data), plant/controller/closed_loop (from the model's
tables, the loop layouts and the generated headers' ports/parameters; the emitted loop code they
wrap comes from compiled.sources; builders: which FMUs a model has). How it is made:
templates/fmu/ rendered by render, package (GUID, binary via binary and headers), archive
(deterministic zips, renamed into place), ssp (the coupled system). The command is
`ahv fmu --out DIR [--model NAME]` (ahv_codegen.cli.fmu; docs/fmi.md).

May import: core, compiled, sim, derive (the symbolic side for the plant's functions). Nothing
of studies, report or cli.
"""
