"""The recorder: a service in the supervisor that reads every tick from the shared memory and writes MCAP
recordings; imports neither the console nor the control process."""
