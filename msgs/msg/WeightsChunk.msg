# A slice of a weights file (safetensors) published by the trainer on
# /pqm/weights; a receiver assembles chunks 0..count-1 of one version and
# swaps weights only when the whole file arrived and checks out.
std_msgs/Header header
# Monotonic weights version; receivers refuse versions older than theirs.
uint64 version
# Which networks: "metric" (critic + actor) or "aimer/<task>".
string part
uint32 index
uint32 count
# Length and FNV-1a 64 hash of the whole file, checked after assembly.
uint64 total_bytes
uint64 hash
uint8[] data
