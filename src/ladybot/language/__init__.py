"""Encode words: instruction tables, user instruction files, sentence encoders and their cache."""
