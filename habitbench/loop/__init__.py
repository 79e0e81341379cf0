"""The loop: one episode (decide, step, perceive, learn) and its drivers: the headless runner,
the Gymnasium env, the resolution of a run's settings, its summary metrics, its pictures."""
