"""Process plumbing below everything: muting C output, the crash tests' hook, the pools' awake-time
deadline, provenance."""
