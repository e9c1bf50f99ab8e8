"""Server side of fl-swarm: weight averaging (FedAvg and soft update), shared memory and shared
network, communication budget, and the aggregator node."""
