//! How a stage reports its progress and its messages: the library never prints; the program
//! (`reloc`) shows bars and lines, a test or a binding may ignore them ([`Silent`]).

/// Progress of long work and messages of the stages.
pub trait Progress: Sync {
    /// Work of `total` units named `what` begins (a new bar).
    fn start(&self, what: &str, total: u64);
    /// The current work's total changed.
    fn set_total(&self, _total: u64) {}
    /// `done` units of the current work are finished.
    fn set(&self, done: u64);
    /// One more unit of the current work is finished.
    fn inc(&self);
    /// A short status shown beside the bar (e.g. the loss).
    fn status(&self, _text: &str) {}
    /// The current work is finished.
    fn finish(&self);
    /// A line for the user (a stage's summary, a warning).
    fn message(&self, text: &str);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _what: &str, _total: u64) {}
    fn set(&self, _done: u64) {}
    fn inc(&self) {}
    fn finish(&self) {}
    fn message(&self, _text: &str) {}
}
