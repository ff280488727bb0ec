"""What the tests and the lab share: fault injectors on a bus, private network
namespaces, a peer that kills drives, the twin's scenario runs, flight cues, the
firmware's recorded script. Product code never imports it."""
