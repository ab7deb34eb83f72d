"""The controller on a flight computer: the export folder (export), the processor-in-the-loop
runs under QEMU (pil, targets), what the controller needs on each target (resources) and its
static analysis (analysis); docs/embedded.md. Its command lines are cli/export.py and cli/pil.py.

May import: core, compiled, sim (the trim the export starts from, the sim a PIL run is compared
with), derive's tables at the top of a module and its emission (render, math constants) on
demand.
"""
