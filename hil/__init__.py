"""The loop that connects firmware and plant: direct (in-process, batched) or over CAN via python-can."""
