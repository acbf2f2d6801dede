"""Embedded world: procedural houses, raycast simulator, navigation graph, episodes, metrics."""
