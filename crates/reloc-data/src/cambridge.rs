//! Cambridge Landmarks pose lists.
