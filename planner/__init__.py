"""Pure computation: scenario, models, placement, relief schedule and the files they produce."""
