<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a PLY floor with a zero-area triangle, a triangle with coincident vertices, a NaN and a zero-length
     vertex normal, under a sphere and a point light. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, 2.2, 2.2" target="0, 0.2, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="ply" id="floor">
        <string name="filename" value="meshes/degenerate.ply"/>
        <ref id="grey"/>
    </shape>
    <bsdf type="diffuse" id="clay"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.35, 0"/>
        <float name="radius" value="0.3"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="1, 3, 1"/>
        <rgb name="intensity" value="20, 20, 20"/>
    </emitter>
</scene>
