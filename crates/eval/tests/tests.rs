mod plot;
mod policies;
