<?xml version="1.0" encoding="utf-8"?>
<!-- Rough gold (GGX, alpha 0.1) under a directional light, direct lighting. -->
<scene version="3.0.0">
    <integrator type="direct"/>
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
    <bsdf type="roughconductor" id="gold">
        <string name="material" value="Au"/>
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.1"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0"/>
        <float name="radius" value="1"/>
        <ref id="gold"/>
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.4, -1, -0.5"/>
        <rgb name="irradiance" value="3, 3, 3"/>
    </emitter>
</scene>
