"""`python -m ahv_codegen.pil`: an alias of `ahv pil`."""
