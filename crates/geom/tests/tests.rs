//! Integration tests of opde-geom: one binary, one module per concern.

mod common;
mod evidence;
mod filters;
mod fps;
mod grid;
mod knn;
mod mesh;
mod normals;
mod perturb;
mod pose;
mod refine;
