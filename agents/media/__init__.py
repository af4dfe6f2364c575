"""What people watch and drive: videos and filmstrips, plots, saved play sessions, the keyboard."""
