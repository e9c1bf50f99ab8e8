"""Wire format of fl-swarm: topic names, QoS profiles and versioned safetensors payloads for
federated weights and experience, carried in std_msgs/UInt8MultiArray."""
