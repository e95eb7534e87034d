"""The ECU process runtime: realtime and lockstep loops, the planner worker, replay."""
