"""Task bindings: the base class, one module per task, and the registry."""
