"""marionet client: the on-disk database cache, local synthesis of every avatar."""
