"""Baseline methods, one plugin module each (registered through the `coin_sumo.methods` entry points)."""
