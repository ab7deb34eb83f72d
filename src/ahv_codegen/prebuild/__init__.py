"""`python -m ahv_codegen.prebuild`: an alias of `ahv prebuild` (ahv_codegen.cli), kept for old scripts."""
