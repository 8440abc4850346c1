"""IMU <-> RTK synchronization from the signals alone (``morpinet-data sync``) and its evidence plot."""
