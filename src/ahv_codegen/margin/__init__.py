"""`python -m ahv_codegen.margin`: an alias of `ahv margin`, kept for old scripts."""
