"""The console commands, one module each: ailgin-train / ailgin-expert (train), ailgin-demos
(demos), ailgin-sweep (sweep), ailgin-analyze (analyze), ailgin-choices (choices)."""
