"""Loss functions: pure functions of tensors, readable in paper order."""
