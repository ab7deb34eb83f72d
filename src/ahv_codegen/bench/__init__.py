"""`python -m ahv_codegen.bench`: an alias of `ahv bench` (ahv_codegen.cli), kept for old scripts."""
