//! 7-Scenes.
