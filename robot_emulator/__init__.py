"""Baxter emulators for tests and demos: a rosbridge v2 server and a rospy node (no real robot)."""
