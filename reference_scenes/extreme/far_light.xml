<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a point light 1e6 away with intensity 1e12: irradiance 1, a near-directional light. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="10000.0"/>
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="ground"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="rectangle" id="plane">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
            <translate y="0.0"/>
        </transform>
        <ref id="ground"/>
    </shape>
    <bsdf type="diffuse" id="clay"><rgb name="reflectance" value="0.6, 0.6, 0.6"/></bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0"/>
        <float name="radius" value="1"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0, 1e6, 0"/>
        <rgb name="intensity" value="1000000000000.0, 1000000000000.0, 1000000000000.0"/>
    </emitter>
</scene>
