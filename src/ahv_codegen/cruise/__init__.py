"""`python -m ahv_codegen.cruise`: an alias of `ahv cruise` (ahv_codegen.cli), kept for old scripts."""
