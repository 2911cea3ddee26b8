"""Generators of the grounder's training sentences (:mod:`.compose`), seeded and deterministic."""
