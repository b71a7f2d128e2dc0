learned: {reject_edge_peak: true}
