"""Process plumbing below everything: muting C output, the crash tests' hook, provenance."""
