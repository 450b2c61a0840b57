"""Input checks shared by the nodes and the offline tools: field, value and stamp checks, the
per-message input path."""
