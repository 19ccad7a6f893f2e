//! Episode files (TOML). (Filled in by the episode-file work.)
