learned: {covariance_inflation: 5.0}
