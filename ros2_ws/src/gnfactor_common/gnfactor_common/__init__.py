"""What every GNFactor node shares: the contract of docs/interfaces.md and the node plumbing."""
