"""The controller side: adaptive fuzzy control, real-time loop, CAN protocol, tuning."""
