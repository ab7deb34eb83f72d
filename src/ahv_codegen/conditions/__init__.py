"""`python -m ahv_codegen.conditions`: an alias of `ahv conditions` (ahv_codegen.cli), kept for old scripts."""
