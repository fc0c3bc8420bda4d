"""The seed papers' published cases, run on the plant alone: `quadsitl validate`."""
