"""Diagnostics that check one link of the chain at a time (thin CLIs in scripts/)."""
