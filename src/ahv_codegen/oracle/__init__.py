"""The oracle: optimal control on the scenario's true plant, a lower bound on what any
controller can do over a window (docs/oracle.md)."""
