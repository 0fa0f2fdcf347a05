"""Real-data input: EPIC-KITCHENS tables, video reading, clip windows, ego-motion."""
