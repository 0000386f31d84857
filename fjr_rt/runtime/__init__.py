"""The real-time side: bus access, fixed-period timing, run records, the controller node."""
