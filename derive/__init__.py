"""The symbolic side of ahv-codegen: model, Lie derivatives, control laws and code emission."""
