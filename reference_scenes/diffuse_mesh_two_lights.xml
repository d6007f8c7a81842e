<?xml version="1.0" encoding="utf-8"?>
<!-- A smooth-shaded diffuse icosphere mesh (PLY with vertex normals) under a point and a directional light: Phong is exact. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="2"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160"/>
            <integer name="height" value="120"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="floor_white">
        <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
        </transform>
        <ref id="floor_white"/>
    </shape>
    <bsdf type="diffuse" id="clay">
        <rgb name="reflectance" value="0.6, 0.6, 0.2"/>
    </bsdf>
    <shape type="ply" id="ball">
        <string name="filename" value="meshes/icosphere3.ply"/>
        <transform name="to_world">
            <translate y="1"/>
        </transform>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="-2, 4, 3"/>
        <rgb name="intensity" value="25, 25, 25"/>
    </emitter>
    <emitter type="directional" id="sun">
        <vector name="direction" value="0.6, -1, -0.2"/>
        <rgb name="irradiance" value="1.2, 1.2, 1.2"/>
    </emitter>
</scene>
