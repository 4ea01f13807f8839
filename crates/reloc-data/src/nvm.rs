//! NVM_V3 reader (VisualSFM): cameras and points.
