"""`python -m ahv_codegen.margin`: an alias of `ahv margin` (ahv_codegen.cli), kept for old scripts."""
