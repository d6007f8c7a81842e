<?xml version="1.0" encoding="utf-8"?>
<!-- A principled (Disney) material under a point light, direct lighting. -->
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
    <bsdf type="principled" id="principled">
        <rgb name="base_color" value="0.8, 0.3, 0.2"/>
        <float name="roughness" value="0.4"/>
        <float name="metallic" value="0.3"/>
        <float name="specular" value="0.5"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0"/>
        <float name="radius" value="1"/>
        <ref id="principled"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="2, 5, 3"/>
        <rgb name="intensity" value="40, 40, 40"/>
    </emitter>
</scene>
