<?xml version="1.0" encoding="utf-8"?>
<!-- Glass and a mirror beside a diffuse sphere: glass and mirror are reported as not fittable, the rest is fitted. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="6"/>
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
    <bsdf type="dielectric" id="glass"/>
    <bsdf type="conductor" id="mirror"/>
    <bsdf type="diffuse" id="clay">
        <rgb name="reflectance" value="0.7, 0.5, 0.3"/>
    </bsdf>
    <shape type="sphere" id="glass_ball">
        <point name="center" value="-1.5, 1, 0"/>
        <float name="radius" value="0.7"/>
        <ref id="glass"/>
    </shape>
    <shape type="sphere" id="mirror_ball">
        <point name="center" value="0, 1, 0"/>
        <float name="radius" value="0.7"/>
        <ref id="mirror"/>
    </shape>
    <shape type="sphere" id="clay_ball">
        <point name="center" value="1.5, 1, 0"/>
        <float name="radius" value="0.7"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="2, 5, 3"/>
        <rgb name="intensity" value="40, 40, 40"/>
    </emitter>
</scene>
