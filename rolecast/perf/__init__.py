"""Speed benchmarks (`rolecast bench`): world, search, team, and the machine's floor."""
