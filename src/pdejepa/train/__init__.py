"""Training the JEPA world model: config, masks, losses, objective, loop."""
