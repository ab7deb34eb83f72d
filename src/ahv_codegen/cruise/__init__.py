"""`python -m ahv_codegen.cruise`: an alias of `ahv cruise`, kept for old scripts."""
