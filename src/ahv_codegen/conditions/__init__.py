"""`python -m ahv_codegen.conditions`: an alias of `ahv conditions`, kept for old scripts."""
