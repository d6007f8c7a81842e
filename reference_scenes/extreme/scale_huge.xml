<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: the sphere-on-plane scene at scale 10000 (intensity x 1e+08): shadow acne and light leaking. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <float name="near_clip" value="100.0"/>
        <float name="far_clip" value="100000000.0"/>
        <transform name="to_world">
            <lookat origin="0, 25000, 60000" target="0, 8000, 0" up="0, 1, 0"/>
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
            <scale value="60000.0"/>
            <translate y="0.0"/>
        </transform>
        <ref id="ground"/>
    </shape>
    <bsdf type="diffuse" id="clay"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 10000, 0"/>
        <float name="radius" value="10000.0"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="20000, 50000, 30000"/>
        <rgb name="intensity" value="4000000000.0, 4000000000.0, 4000000000.0"/>
    </emitter>
</scene>
