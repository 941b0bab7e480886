"""Animation: the lip animator and its native C kernel."""
