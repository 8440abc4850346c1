# morpinet_msgs/msg/SyncedImu: one IMU sample on the synced 120 Hz grid, body frame, SI units.
# Channels /imu/<ID> of a synced MCAP (message encoding cdr). log_time: the common time base
# in ns (GNSS UTC after sync; 0 at the first epoch for the published import).
# Body frame: x forward, y right, z down.

# index of the source sample: the raw export's PacketCounter (sync) or the row of the
# published .npy (import); >= 0
int64 packet_counter
# specific force, body frame, m/s^2
float64 accel_x_mps2
float64 accel_y_mps2
float64 accel_z_mps2
# angular rate, body frame, rad/s
float64 gyro_x_rps
float64 gyro_y_rps
float64 gyro_z_rps
