"""`python -m ahv_codegen.campaign`: an alias of `ahv campaign`, kept for old scripts."""
