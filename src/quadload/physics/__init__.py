"""The plant's equations of motion (pure functions, standard library only)."""
