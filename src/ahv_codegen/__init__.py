"""ahv-codegen: exact feedback-linearised AHV model as standalone C, and an RBF-DSC loop around it."""
