"""What every stage shares and none owns: errors, run folders and their locks, atomic saves, checked reads,
config types, precision, threads, file names, seeds, third-party quieting."""
