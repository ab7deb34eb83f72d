"""`python -m ahv_codegen.campaign`: an alias of `ahv campaign` (ahv_codegen.cli), kept for old scripts."""
