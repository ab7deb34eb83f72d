"""`python -m ahv_codegen.prebuild`: an alias of `ahv prebuild`, kept for old scripts."""
