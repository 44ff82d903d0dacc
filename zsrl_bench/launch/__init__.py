"""Launching: grid files and their cells, local workers and Slurm through submitit."""
