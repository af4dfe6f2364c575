"""What people watch: videos and filmstrips, plots, saved episodes and play sessions. It draws and
saves episodes (:class:`agents.episode.EpisodeResult`) but runs none: the experiments run them, and
may import this package, never the other way (docs/design.md section 3)."""
