# default: the package's defaults, LocalizerConfig() unchanged (the recommended settings).
{}
