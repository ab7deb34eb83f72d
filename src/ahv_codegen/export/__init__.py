"""`python -m ahv_codegen.export`: an alias of `ahv export`."""
