"""`python -m ahv_codegen.bench`: an alias of `ahv bench`, kept for old scripts."""
