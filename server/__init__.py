"""marionet world server: imports protocol and motion_db, never synthesizes poses."""
