"""Batch studies: many runs in parallel (resumable), the paper's protocol, comparisons, the
findings map, the lever-press and two-step studies."""
