"""The controller on a flight computer: export folder, cross builds, processor in the loop and
the resources a step needs (docs/embedded.md)."""
