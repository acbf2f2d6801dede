"""Pure decisions on maps: frontiers, values, paths."""
