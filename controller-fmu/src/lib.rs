//! (grown by later steps)
