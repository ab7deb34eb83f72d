"""Emitted code and its libraries: the one resolver of emitted code (sources: committed or
generated, which model, which structure, where), the build cache (build), loading (model:
CompiledModel; loop_library; batch_library), the packing of a run's inputs (params) and the
libraries to prebuild.

May import: core, and derive (its tables; the symbolic side only lazily, where code is generated
on demand). Nothing of sim, studies, report, fmu or cli.
"""
