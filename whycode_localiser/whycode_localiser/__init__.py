"""WhyCode-compatible circular marker generator, detector and localiser node that publishes robot
poses in the arena frame from an overhead camera."""
