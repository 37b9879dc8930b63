"""Workers: claim an episode, build the world, serve the API to one program, judge, record."""
