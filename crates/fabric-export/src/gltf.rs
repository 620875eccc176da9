pub fn write_glb(_p: &fabric_model::FabricParams, _m: &crate::mesh::Mesh, _t: usize, _path: &std::path::Path) -> crate::Result<()> { Ok(()) }
