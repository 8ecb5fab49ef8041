"""Multi-drone 3D tracking: cross-view and temporal association, Kalman filters, lifecycle."""
