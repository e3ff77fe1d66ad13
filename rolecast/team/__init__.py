"""Team mode: the launcher, the processes' composition, the router and the run summary."""
