"""Component-wise validation against the shipped references, and fault injection."""
