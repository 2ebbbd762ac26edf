//! granflux-proto: see ARCHITECTURE.md (not yet implemented; issue 5).
